"""Training: configs, pairs, loss, checkpoints, exact resume, CLI and 2-process DDP."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from siamevent.data.sequence import Sequence
from siamevent.errors import CheckpointError, ConfigError
from siamevent.events import EventStream
from siamevent.training.checkpoint import load_model, save_checkpoint
from siamevent.training.config import ExperimentConfig, ModelConfig, SceneSettings, TrainConfig, preset
from siamevent.training.losses import balanced_logistic_loss, balanced_weights, response_labels
from siamevent.geometry import pixels_in_region
from siamevent.training.pairs import GeneratorSource, PairSampler, TrainingPair, collate_pairs

from processes import HAS_PROC, children, wait_until_ended

WIDTH, HEIGHT, ROWS, ROW_US = 96, 72, 16, 20_000


def write_sequence(path: Path, seed: int) -> Sequence:
    """A bright square moving over noise: events on its border, one frame per GT row."""
    import cv2

    rng = np.random.default_rng(seed)
    ts = np.arange(ROWS, dtype=np.int64) * ROW_US
    start, velocity = rng.uniform(25, 40, 2), rng.uniform(-40, 40, 2) * 1e-6
    boxes = np.array([[*(start + velocity * t), 18.0, 14.0] for t in ts])
    xs, ys, tt, ps = [], [], [], []
    for k in range(ROWS):
        x, y, w, h = boxes[k]
        n = 300
        side = rng.integers(0, 4, n)
        u = rng.uniform(0, 1, n)
        ex = np.where(side < 2, x + u * w, np.where(side == 2, x, x + w))
        ey = np.where(side < 2, np.where(side == 0, y, y + h), y + u * h)
        xs.append(np.clip(ex, 0, WIDTH - 1).astype(int))
        ys.append(np.clip(ey, 0, HEIGHT - 1).astype(int))
        tt.append(ts[k] - ROW_US + 1 + rng.integers(0, ROW_US, n))
        ps.append(rng.integers(0, 2, n))
    t = np.concatenate(tt)
    order = np.argsort(t, kind="stable")
    stream = EventStream.from_arrays(np.concatenate(xs)[order], np.concatenate(ys)[order], t[order],
                                     np.concatenate(ps)[order], WIDTH, HEIGHT)
    background = rng.integers(0, 60, (HEIGHT, WIDTH, 3)).astype(np.uint8)

    def write_frames(tmp: Path) -> None:
        (tmp / "frames").mkdir()
        for k, (x, y, w, h) in enumerate(boxes):
            frame = background.copy()
            frame[int(y):int(y + h), int(x):int(x + w)] = 220
            cv2.imwrite(str(tmp / "frames" / f"{k:06d}.png"), frame)

    return Sequence.create(path, stream, boxes, ts, {"source": "test"}, extra_writer=write_frames)


def write_split(root: Path, seeds, num_train: int) -> Path:
    """Sequences ``seq0`` ... (one per seed) under ``root``, the first ``num_train`` of them the
    ``train`` split of its ``splits.json`` and the rest ``val``."""
    names = [f"seq{k}" for k in range(len(seeds))]
    for name, seed in zip(names, seeds):
        write_sequence(root / name, seed=seed)
    (root / "splits.json").write_text(json.dumps({"train": names[:num_train], "val": names[num_train:]}))
    return root


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("dataset")
    for k in range(2):
        write_sequence(root / f"seq{k}", seed=k)
    return root


def tiny_config(dataset_dir: Path, **train) -> ExperimentConfig:
    base = ExperimentConfig(
        name="tiny",
        model=ModelConfig(representation="count2", exemplar_size=95, instance_size=127, width_mult=0.25),
    )
    settings = {"epochs": 2, "epoch_size": 8, "batch_size": 2, "checkpoint_every_steps": 2,
                "source": "dataset", "data_dir": str(dataset_dir), "num_threads": 1,
                "pairs": {"edge_init": False, "template_window_us": 20_000, "search_window_us": 20_000,
                          "max_gap_us": 60_000, "min_events": 5},
                **train}
    return base.replace(train={**base.train.to_dict(), **settings})


# ------------------------------------------------------------------ config
def test_presets_and_overrides_round_trip(tmp_path):
    paper = preset("paper")
    assert (paper.model.exemplar_size, paper.model.instance_size, paper.model.bins) == (127, 255, 9)
    assert (paper.train.epochs, paper.train.momentum, paper.train.weight_decay) == (50, 0.9, 5e-4)
    changed = paper.with_overrides(["train.pairs.edge_init=false", "model.representation=count2"])
    assert changed.train.pairs.edge_init is False and changed.model.representation == "count2"
    for name in ("c.json", "c.yaml"):
        changed.save(tmp_path / name)
        assert ExperimentConfig.load(tmp_path / name) == changed
    with pytest.raises(ConfigError, match="unknown key"):
        paper.with_overrides(["train.batchsize=3"])
    with pytest.raises(ConfigError, match="unknown preset"):
        preset("slow")


def test_learning_rate_decays_exponentially_from_initial_to_final():
    train = preset("paper").train
    rates = [train.learning_rate(e) for e in range(train.epochs)]
    assert rates[0] == pytest.approx(1e-2) and rates[-1] == pytest.approx(1e-5)
    ratios = np.array(rates[1:]) / np.array(rates[:-1])
    np.testing.assert_allclose(ratios, ratios[0])


# -------------------------------------------------------------------- loss
def test_labels_mark_cells_within_radius_three():
    labels = response_labels(17, 3.0)
    assert labels[8, 8] == 1 and labels[8, 11] == 1 and labels[8, 12] == 0 and labels[10, 10] == 1
    assert int(labels.sum()) == 29  # lattice points with x^2 + y^2 <= 9


def test_gaussian_labels_are_soft_and_weigh_the_cells_above_half_as_positives():
    labels = response_labels(17, 3.0, sigma=1.0)
    assert labels[8, 8] == 1 and float(labels[8, 9]) == pytest.approx(np.exp(-0.5))
    assert float(labels[8, 10]) == pytest.approx(np.exp(-2.0)) and float(labels[0, 0]) < 1e-20
    assert int((labels > 0.5).sum()) == 5  # the centre and its four neighbours
    weights = balanced_weights(labels.expand(2, 1, 17, 17))
    assert float(weights[labels.expand(2, 1, 17, 17) > 0.5].sum()) == pytest.approx(0.5)
    peaked = torch.full((1, 1, 17, 17), -4.0)
    peaked[..., 8, 8] = 4.0
    off_centre = torch.roll(peaked, 1, dims=-1)
    # the disc of radius 1 labels both peaks alike; the soft labels prefer the centred one
    assert float(balanced_logistic_loss(peaked, 1.0)) == pytest.approx(float(balanced_logistic_loss(off_centre, 1.0)))
    assert float(balanced_logistic_loss(peaked, sigma=1.0)) < float(balanced_logistic_loss(off_centre, sigma=1.0))
    with pytest.raises(ConfigError, match="label_sigma"):
        TrainConfig(label_sigma=-1.0)


def test_balanced_loss_weights_half_positive_half_negative():
    labels = response_labels(17, 3.0).expand(2, 1, 17, 17)
    weights = balanced_weights(labels)
    assert float(weights.sum()) == pytest.approx(1.0)
    assert float(weights[labels > 0].sum()) == pytest.approx(0.5)
    assert float(balanced_logistic_loss(torch.zeros(2, 1, 17, 17))) == pytest.approx(np.log(2))
    responses = torch.randn(2, 1, 17, 17)
    pos, neg = responses[labels > 0], responses[labels == 0]
    manual = 0.5 * torch.log1p(torch.exp(-pos)).mean() + 0.5 * torch.log1p(torch.exp(neg)).mean()
    assert float(balanced_logistic_loss(responses)) == pytest.approx(float(manual), rel=1e-5)


# ------------------------------------------------------------------- pairs
def test_pairs_are_deterministic_and_respect_the_time_constraints(dataset_dir):
    config = tiny_config(dataset_dir)
    first, second = PairSampler(config), PairSampler(config)
    pairs = config.train.pairs
    seen = set()
    for index in range(6):
        a, b = first.pair(1, index), second.pair(1, index)
        np.testing.assert_array_equal(a.search.x, b.search.x)
        assert a.template.region == b.template.region and a.search_window == b.search_window
        t2, t4 = a.template_window[1], a.search_window[1]
        assert a.template_window[1] - a.template_window[0] == pairs.template_window_us
        assert 0 < t4 - t2 <= pairs.max_gap_us
        assert a.search_window[0] >= t2 - pairs.max_overlap_us
        assert np.all((a.search.t >= a.search_window[0]) & (a.search.t <= t4))
        assert min(len(a.template), len(a.search)) >= pairs.min_events
        seen.add((a.sequence, t2, t4, a.search.region))
    assert len(seen) > 1


def test_search_window_range_draws_window_lengths_per_pair(dataset_dir):
    config = tiny_config(dataset_dir, pairs={"edge_init": False, "template_window_us": 20_000,
                                             "search_window_range_us": [5_000, 40_000],
                                             "max_gap_us": 60_000, "min_events": 5})
    first, second = PairSampler(config), PairSampler(config)
    lengths = []
    for index in range(8):
        a, b = first.pair(0, index), second.pair(0, index)
        assert a.search_window == b.search_window
        length = a.search_window[1] - a.search_window[0]
        assert 5_000 <= length <= 40_000
        assert a.search_window[0] >= a.template_window[1] - config.train.pairs.max_overlap_us
        assert np.all((a.search.t >= a.search_window[0]) & (a.search.t <= a.search_window[1]))
        lengths.append(length)
    assert len(set(lengths)) > 1
    with pytest.raises(ConfigError, match="search_window_range_us"):
        config.with_overrides(["train.pairs.search_window_range_us=[30000,10000]"])


def test_search_density_cap_keeps_the_latest_events_of_the_crop(dataset_dir):
    config = tiny_config(dataset_dir)
    capped = PairSampler(config.with_overrides(["train.pairs.max_search_density=0.002"]))
    for index in range(4):
        full = PairSampler(config).pair(0, index)
        search, window = capped._cap_density(full.search, full.search_window)
        _, _, rw, rh = full.search.region
        limit = max(int(0.002 * rw * rh), 1)
        assert 0 < len(search) < len(full.search) and search.region == full.search.region
        np.testing.assert_array_equal(search.t, full.search.t[-len(search):])
        assert window == (int(search.t[0]) - 1, full.search_window[1])
        inside = pixels_in_region(search.x + search.origin_x, search.y + search.origin_y, *search.region)
        assert int(inside.sum()) == limit
        drawn = capped.pair(0, index)
        inside = pixels_in_region(drawn.search.x + drawn.search.origin_x, drawn.search.y + drawn.search.origin_y,
                                  *drawn.search.region)
        assert int(inside.sum()) <= max(int(0.002 * drawn.search.region[2] * drawn.search.region[3]), 1)


def test_search_is_centred_on_the_target_up_to_the_augmentation(dataset_dir):
    config = tiny_config(dataset_dir)
    sampler = PairSampler(config)
    sequence = Sequence(dataset_dir / "seq0")
    for index in range(8):
        pair = sampler.pair(0, index)
        if pair.sequence != "seq0":
            continue
        row = int(np.flatnonzero(sequence.timestamps_us == pair.search_window[1])[0])
        x, y, w, h = sequence.groundtruth[row]
        cx, cy, rw, rh = pair.search.region
        shift = config.train.pairs.max_shift_px
        assert abs(cx - (x + w / 2)) <= shift * rw / config.model.instance_size + 1e-9
        assert abs(cy - (y + h / 2)) <= shift * rh / config.model.instance_size + 1e-9
        nominal = (w + (w + h) / 2) * config.model.instance_size / config.model.exemplar_size
        assert abs(rw / nominal - 1) <= config.train.pairs.max_stretch + 1e-9


def test_frames_mode_and_edge_init_pairs(dataset_dir):
    frames = tiny_config(dataset_dir).replace(model=ModelConfig(representation="frames", exemplar_size=95,
                                                                instance_size=127, width_mult=0.25))
    pair = PairSampler(frames).pair(0, 0)
    assert pair.template.shape == (3, 95, 95) and pair.search.shape == (3, 127, 127)
    assert pair.search.max() > 100  # the bright square is in the search crop
    batch = collate_pairs([pair, pair])
    assert batch["search"].shape == (2, 3, 127, 127)

    edge = tiny_config(dataset_dir, pairs={"edge_init": True, "max_gap_us": 60_000, "min_events": 5})
    pair = PairSampler(edge).pair(0, 0)
    t2 = pair.template_window[1]
    assert len(pair.template) > 0 and np.all(pair.template.t <= t2)
    assert np.all(pair.template.t > t2 - edge.train.pairs.template_window_us)


def test_generator_source_is_reproducible():
    config = ExperimentConfig.from_dict({
        "model": {"representation": "count2", "exemplar_size": 95, "instance_size": 127},
        "train": {"scene": {"width": 128, "height": 96, "duration_us": 100_000, "pairs_per_scene": 2},
                  "pairs": {"edge_init": False}},
    })
    a, b = PairSampler(config).pair(0, 1), PairSampler(config).pair(0, 1)
    assert isinstance(a, TrainingPair) and len(a.search) > 0
    np.testing.assert_array_equal(a.search.t, b.search.t)
    assert a.search.region == b.search.region


def test_scene_settings_reach_the_generator():
    settings = {"target_size_range": [8, 48], "camera_motion_prob": 0.9, "photo_background_prob": 0.8,
                "num_distractors_range": [2, 6], "speed_range_px_s": [40, 480],
                "camera_speed_range_px_s": [20, 360]}
    config = ExperimentConfig.from_dict({"train": {"scene": settings}})
    scene = GeneratorSource(config).scene_config
    for name, value in settings.items():
        assert getattr(scene, name) == (tuple(value) if isinstance(value, list) else value), name
    # Passed-through fields keep the generator's defaults, except the two made cheaper for training.
    from siamevent.scenes.generator import SceneConfig

    defaults, generator = SceneSettings(), SceneConfig()
    for field in dataclasses.fields(SceneSettings):
        if hasattr(generator, field.name) and field.name not in ("duration_us", "render_fps"):
            assert getattr(defaults, field.name) == getattr(generator, field.name), field.name


# ------------------------------------------------------------- checkpoints
@pytest.fixture(scope="module")
def saved_checkpoint(tmp_path_factory, dataset_dir):
    from siamevent.models import SiamEventNet

    config = tiny_config(dataset_dir)
    torch.manual_seed(0)
    net = SiamEventNet(config.model).eval()
    path = tmp_path_factory.mktemp("ckpt") / "model.pt"
    save_checkpoint(path, net, config)
    return path, net, config


def test_checkpoint_round_trip(saved_checkpoint):
    path, net, config = saved_checkpoint
    loaded, loaded_config = load_model(path)
    assert loaded_config == config and (path.parent / "config.json").is_file()
    z, x = torch.randn(1, 2, 95, 95), torch.randn(1, 2, 127, 127)
    with torch.no_grad():
        torch.testing.assert_close(loaded(z, x), net(z, x))


def test_corrupt_and_truncated_checkpoints_raise(saved_checkpoint, tmp_path):
    path, _, _ = saved_checkpoint
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match=r"not a PyTorch checkpoint \(it starts with b'not '"):
        load_model(garbage)
    pickled_object = tmp_path / "object.pt"
    torch.save({"format": "siamevent-checkpoint", "object": SystemError("not a tensor")}, pickled_object)
    with pytest.raises(CheckpointError, match="holds Python objects besides tensors, which a weights-only load"):
        load_model(pickled_object)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_model(truncated)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(2)}, foreign)
    with pytest.raises(CheckpointError, match="not a siamevent checkpoint"):
        load_model(foreign)
    with pytest.raises(CheckpointError, match="not found"):
        load_model(tmp_path / "missing.pt")


def _rewrite(path: Path, out: Path, edit) -> Path:
    payload = torch.load(path, weights_only=True)
    edit(payload)
    payload.pop("checksum", None)  # as in checkpoints written before checksums, so the key and shape checks speak
    torch.save(payload, out)
    return out


def test_mismatched_checkpoints_name_what_differs(saved_checkpoint, tmp_path):
    path, _, config = saved_checkpoint

    def drop_and_add(payload):
        payload["model"].pop("head.bias")
        payload["model"]["extra.weight"] = torch.zeros(1)

    with pytest.raises(CheckpointError, match=r"missing keys: head\.bias.*unexpected keys: extra\.weight"):
        load_model(_rewrite(path, tmp_path / "keys.pt", drop_and_add))

    def reshape(payload):
        payload["model"]["backbone.conv1.0.weight"] = torch.zeros(3, 3, 3, 3)

    with pytest.raises(CheckpointError, match=r"backbone\.conv1\.0\.weight \(3, 3, 3, 3\) vs model"):
        load_model(_rewrite(path, tmp_path / "shape.pt", reshape))

    with pytest.raises(CheckpointError, match="representation: checkpoint 'count2' vs expected 'est'"):
        load_model(path, expected=config.model.replace(representation="est"))

    def bad_config(payload):
        payload["config"] = json.dumps({"model": {"colour": 1}})

    with pytest.raises(CheckpointError, match="stored config is invalid"):
        load_model(_rewrite(path, tmp_path / "config.pt", bad_config))


# ---------------------------------------------------------- train / resume
def _log(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines()]


def test_resume_after_a_kill_gives_identical_losses_and_weights(dataset_dir, tmp_path):
    from siamevent.training.trainer import train

    config = tiny_config(dataset_dir)  # 2 epochs x 4 steps, checkpoint every 2 steps
    straight = tmp_path / "straight"
    train(config, straight, progress=False)

    killed = tmp_path / "killed"

    def kill_at_step_7(record):
        if record["step"] == 7:
            raise KeyboardInterrupt  # after step 7's log line, before any checkpoint of it

    with pytest.raises(KeyboardInterrupt):
        train(config, killed, on_step=kill_at_step_7, progress=False)
    assert len(_log(killed)) == 7 and not (killed / "model.pt").exists()
    summary = train(config, killed, resume=True, progress=False)
    assert summary["steps_this_run"] == 2  # restarted from the step-6 checkpoint

    losses = [r["loss"] for r in _log(straight)]
    assert len(losses) == 8 and [r["step"] for r in _log(killed)] == list(range(1, 9))
    assert [r["loss"] for r in _log(killed)] == losses
    a, _ = load_model(straight / "model.pt")
    b, _ = load_model(killed / "model.pt")
    for (name, ta), tb in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(ta, tb), name
    assert np.isfinite(losses).all()


def test_resume_refuses_a_changed_config_and_a_fresh_run_refuses_an_old_dir(dataset_dir, tmp_path):
    from siamevent.training.trainer import train

    config = tiny_config(dataset_dir, epochs=1, epoch_size=4)
    train(config, tmp_path, progress=False)
    with pytest.raises(ConfigError, match="--resume"):
        train(config, tmp_path, progress=False)
    with pytest.raises(CheckpointError, match="batch_size"):
        train(config.replace(train=config.train.replace(batch_size=1)), tmp_path, resume=True, progress=False)


def test_a_damaged_resume_checkpoint_is_one_line_naming_what_to_do(dataset_dir, tmp_path):
    from siamevent.training.trainer import train

    config = tiny_config(dataset_dir, epochs=1, epoch_size=4)
    train(config, tmp_path, progress=False)
    last = tmp_path / "last.pt"
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    with pytest.raises(CheckpointError) as raised:
        train(config, tmp_path, resume=True, progress=False)
    message = str(raised.value)
    assert "\n" not in message and "If you are seeing this error" not in message
    assert message.startswith(f"{last}: cannot read checkpoint (corrupt or truncated file?)")
    assert message.endswith(f"this run cannot be resumed: start a new --out (--init-weights {tmp_path / 'model.pt'} "
                            "starts from its weights)")


def test_a_run_that_fails_before_its_first_step_leaves_no_run_directory(dataset_dir, tmp_path):
    """A missing --val made `siamevent train` leave config.json and an empty log in a new --out."""
    from siamevent.cli import main as cli_main

    out = tmp_path / "new" / "run"
    mine = tmp_path / "kept"
    mine.mkdir()
    (mine / "notes.txt").write_text("the user's")
    config = tiny_config(dataset_dir, epochs=1, epoch_size=2)
    config_file = tmp_path / "tiny.json"
    config.save(config_file)
    for target in (out, mine):
        assert cli_main(["train", "--config", str(config_file), "--out", str(target), "--val",
                         str(tmp_path / "missing"), "--no-progress"]) != 0
    assert not (tmp_path / "new").exists()
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    assert cli_main(["train", "--config", str(config_file), "--out", str(out), "--no-progress"]) == 0
    assert (out / "last.pt").is_file()


def test_init_weights_fine_tunes_from_a_checkpoint_and_rejects_another_model(dataset_dir, saved_checkpoint,
                                                                              tmp_path):
    from siamevent.training.trainer import train

    path, net, config = saved_checkpoint
    # a vanishing learning rate: one step leaves the conv weights where the checkpoint put them
    config = tiny_config(dataset_dir, epochs=1, epoch_size=2, lr_initial=1e-12, lr_final=1e-12)
    train(config.replace(train=config.train.replace(init_weights=str(path))), tmp_path / "tuned", progress=False)
    train(config, tmp_path / "fresh", progress=False)
    start = net.state_dict()["backbone.conv1.0.weight"]
    tuned, tuned_config = load_model(tmp_path / "tuned" / "model.pt")
    fresh, _ = load_model(tmp_path / "fresh" / "model.pt")
    torch.testing.assert_close(tuned.state_dict()["backbone.conv1.0.weight"], start)
    assert not torch.allclose(fresh.state_dict()["backbone.conv1.0.weight"], start)
    assert tuned_config.train.init_weights == str(path)  # the provenance stays in the run's config

    other = config.replace(model=config.model.replace(width_mult=0.5),
                           train=config.train.replace(init_weights=str(path)))
    with pytest.raises(CheckpointError, match="width_mult: checkpoint 0.25 vs expected 0.5"):
        train(other, tmp_path / "other", progress=False)


def test_cli_train_frames_baseline(dataset_dir, tmp_path, capsys):
    from siamevent.cli import main

    config = tiny_config(dataset_dir).replace(model=ModelConfig(representation="frames", exemplar_size=95,
                                                                instance_size=127, width_mult=0.25))
    config.save(tmp_path / "frames.yaml")
    out = tmp_path / "run"
    code = main(["train", "--config", str(tmp_path / "frames.yaml"), "--out", str(out), "--epochs", "1",
                 "--epoch-size", "2", "--set", "train.batch_size=2", "--data", str(dataset_dir),
                 "--no-progress"])
    assert code == 0
    assert "trained 1 steps" in capsys.readouterr().out
    assert ExperimentConfig.load(out / "config.json").train.epoch_size == 2
    assert load_model(out / "model.pt")[1].model.representation == "frames"
    assert main(["train", "--config", "nope", "--out", str(out)]) == 1


def test_torchrun_two_processes_with_gloo(dataset_dir, tmp_path):
    config = tiny_config(dataset_dir, epochs=1, epoch_size=4, batch_size=1)
    config.save(tmp_path / "tiny.json")
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
         "-m", "siamevent.cli", "train", "--config", str(tmp_path / "tiny.json"), "--out", str(out),
         "--no-progress"],
        capture_output=True, text=True, timeout=240, env=env,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.count("trained 2 steps") == 1 and "2 process(es)" in result.stdout
    log = _log(out)
    assert [r["step"] for r in log] == [1, 2] and all(np.isfinite(r["loss"]) for r in log)
    load_model(out / "model.pt")


@contextlib.contextmanager
def _background_run(config: ExperimentConfig, tmp_path: Path):
    """``siamevent train`` of ``config`` in a subprocess, yielded once it has logged 3 steps and has its
    loader worker: ``(process, out_dir, command)``; killed on the way out if it still runs."""
    import time

    config.save(tmp_path / "tiny.json")
    out = tmp_path / "run"
    command = [sys.executable, "-m", "siamevent.cli", "train", "--config", str(tmp_path / "tiny.json"),
               "--out", str(out), "--no-progress"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        deadline = time.monotonic() + 180
        while not ((out / "train_log.jsonl").exists() and len(_log(out)) >= 3 and children(process.pid)):
            assert process.poll() is None, process.stderr.read()[-3000:]
            assert time.monotonic() < deadline, "the run logged no steps in 180 s"
            time.sleep(0.2)
        yield process, out, command
    finally:
        if process.poll() is None:
            process.kill()


@pytest.mark.skipif(not HAS_PROC, reason="needs Linux /proc to find the worker processes")
def test_sigterm_stops_training_with_its_loader_workers(dataset_dir, tmp_path):
    import signal

    # `kill PID` on a nohup'd run: before, the trainer died at once and its data-loader worker
    # lived on as an orphan, still holding its copy of the training events.
    with _background_run(tiny_config(dataset_dir, epochs=1000, num_workers=1), tmp_path) as (process, out, _):
        workers = children(process.pid)
        # `pkill -f` signals the workers too, as their command line is the trainer's. The trainer is
        # held stopped until its worker has died, so that the worker's SIGCHLD is pending with the
        # SIGTERM when it runs again: the race that printed "Signal 17 ignored due to race condition".
        process.send_signal(signal.SIGSTOP)
        for worker in workers:
            os.kill(worker, signal.SIGTERM)
        wait_until_ended(workers, timeout=10)
        process.send_signal(signal.SIGTERM)
        process.send_signal(signal.SIGCONT)
        _, err = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGTERM, err[-3000:]
    assert err.strip().splitlines()[-1] == "siamevent train: terminated", err[-5000:]
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert not wait_until_ended(workers, timeout=10), "a data-loader worker outlived the run"
    assert (out / "last.pt").exists() and not (out / "model.pt").exists()


def test_a_broken_connection_to_the_loader_names_the_worker_death_behind_it(monkeypatch):
    import signal
    from types import SimpleNamespace

    from siamevent.training import trainer

    # A worker that dies while it hands over a batch breaks the connection before torch has seen
    # it end; one CI run reported that as "a file: connection reset by peer" and code 1.
    monkeypatch.setattr(trainer, "WORKER_END_WAIT_S", 0.01)

    def loader(*exit_codes):
        workers = [SimpleNamespace(pid=100 + k, exitcode=code, join=lambda timeout: None)
                   for k, code in enumerate(exit_codes)]
        return SimpleNamespace(_iterator=SimpleNamespace(_workers=workers))

    broken = ConnectionResetError(104, "Connection reset by peer")
    death = trainer.loader_worker_death(broken, loader(None, -signal.SIGTERM))
    assert death == trainer.WorkerDeath("DataLoader worker (pid 101) is killed by signal: Terminated", True)
    death = trainer.loader_worker_death(EOFError(), loader(-signal.SIGKILL))
    assert death == trainer.WorkerDeath("DataLoader worker (pid 100) is killed by signal: Killed", False)
    assert trainer.loader_worker_death(broken, loader(None)) is None  # workers alive: not a death
    assert trainer.loader_worker_death(OSError("disk full"), loader(-signal.SIGKILL)) is None
    torch_seen = RuntimeError("DataLoader worker (pid(s) 7) exited unexpectedly")
    assert trainer.loader_worker_death(torch_seen, loader(-signal.SIGTERM)).by_sigterm
    assert not trainer.loader_worker_death(torch_seen, loader(1)).by_sigterm


@pytest.mark.skipif(not HAS_PROC, reason="needs Linux /proc to find the worker processes")
def test_a_terminated_loader_worker_ends_the_run_as_terminated(dataset_dir, tmp_path):
    import signal

    # The order in which the trainer handles its SIGTERM and its worker's SIGCHLD is up to the
    # kernel and the trainer's threads (one CI run handled the SIGCHLD first, and the run ended
    # with "the data-loader worker died" and code 1). This is that order at its extreme: the
    # worker alone is terminated, and the run ends as terminated all the same.
    with _background_run(tiny_config(dataset_dir, epochs=1000, num_workers=1), tmp_path) as (process, out, _):
        for worker in children(process.pid):
            os.kill(worker, signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGTERM, err[-3000:]
    assert err.strip().splitlines()[-1] == "siamevent train: terminated", err[-5000:]
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert (out / "last.pt").exists() and not (out / "model.pt").exists()


@pytest.mark.skipif(not HAS_PROC, reason="finds the loader worker through /proc")
def test_a_killed_loader_worker_ends_training_with_one_line_and_the_checkpoint_resumes(dataset_dir, tmp_path):
    import signal

    # The kernel's out-of-memory killer sends SIGKILL to the largest process, which is the
    # loader worker (it holds the split's events and frames). torch raises its error from a
    # signal handler wherever the trainer is, once inside an events.h5 reader, which called the
    # file corrupt.
    config = tiny_config(dataset_dir, epochs=1000, num_workers=1, checkpoint_every_steps=1)
    with _background_run(config, tmp_path) as (process, out, command):
        for worker in children(process.pid):
            os.kill(worker, signal.SIGKILL)
        _, err = process.communicate(timeout=60)
    assert process.returncode != 0 and "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert line.startswith("siamevent train: error: ") and "data-loader worker died" in line
    assert "killed by signal" in line and "--resume" in line and "corrupt" not in line

    epochs = _log(out)[-1]["epoch"] + 2  # the recovery the line names, run to an end soon after
    finished = subprocess.run([*command, "--resume", "--set", f"train.epochs={epochs}"], capture_output=True,
                              text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert finished.returncode == 0, finished.stderr[-3000:]
    assert [r["step"] for r in _log(out)] == list(range(1, 4 * epochs + 1)) and (out / "model.pt").exists()
