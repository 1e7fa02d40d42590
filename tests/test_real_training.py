"""Training on real sequences: splits, GT-interval windows, edge-init cache, input
normalisation, backbone transfer, validation with best.pt, and divergence."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from siamevent.data.sequence import Dataset
from siamevent.errors import ConfigError, SequenceError, TrainingDivergedError
from siamevent.models import SiamEventNet
from siamevent.models.siamese import normalize_crops
from siamevent.training.checkpoint import load_model, save_checkpoint
from siamevent.training.config import ExperimentConfig, ModelConfig
from siamevent.training.pairs import PairSampler, _edge_init_events
from tests.test_training import ROW_US, tiny_config, write_sequence, write_split


@pytest.fixture(scope="module")
def split_dir(tmp_path_factory) -> Path:
    return write_split(tmp_path_factory.mktemp("split_dataset"), seeds=(10, 11, 12), num_train=2)


def test_dataset_split_selects_the_named_sequences_and_rejects_unknown_ones(split_dir, tmp_path):
    assert Dataset(split_dir, split="train").names == ["seq0", "seq1"]
    assert Dataset(split_dir, split="val").names == ["seq2"]
    assert len(Dataset(split_dir)) == 3
    with pytest.raises(SequenceError, match="no split 'test'"):
        Dataset(split_dir, split="test")
    (tmp_path / "seq").mkdir()
    write_sequence(tmp_path / "only", seed=1)
    with pytest.raises(SequenceError, match="splits.json: not found"):
        Dataset(tmp_path, split="train")
    (tmp_path / "splits.json").write_text(json.dumps({"train": ["only", "gone"]}))
    with pytest.raises(SequenceError, match="not here: gone"):
        Dataset(tmp_path, split="train")


def test_gt_interval_pairs_see_exactly_the_trackers_update_window(split_dir):
    config = tiny_config(split_dir, data_split="train", pairs={
        "edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US, "min_events": 5})
    sampler = PairSampler(config)
    for index in range(12):
        pair = sampler.pair(0, index)
        assert pair.sequence in ("seq0", "seq1")
        t3, t4 = pair.search_window
        assert t4 - t3 == ROW_US  # one GT interval of this 50 Hz sequence
        times = pair.search.t
        assert len(times) and times.min() > t3 and times.max() <= t4  # (t_{k-1}, t_k], as the tracker's
        assert 0 < t4 - pair.template_window[1] <= 10 * ROW_US


def test_search_reach_pairs_take_earlier_events_only_under_the_cap(split_dir):
    pairs = {"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US, "min_events": 5}
    reach = 3 * ROW_US
    for cap, reaches in ((50.0, True), (0.0005, False)):
        base = PairSampler(tiny_config(split_dir, data_split="train", pairs={**pairs, "max_search_density": cap}))
        sampler = PairSampler(tiny_config(split_dir, data_split="train",
                                          pairs={**pairs, "max_search_density": cap, "search_reach_us": reach}))
        for index in range(6):
            plain, pair = base.pair(0, index), sampler.pair(0, index)
            t4 = pair.search_window[1]
            assert plain.search_window[1] == t4 and plain.sequence == pair.sequence
            if reaches:
                assert pair.search_window == (t4 - reach, t4)
                assert t4 - reach < pair.search.t.min() <= t4 - ROW_US
            else:
                assert pair.search_window == plain.search_window
                np.testing.assert_array_equal(pair.search.t, plain.search.t)
    with pytest.raises(ConfigError, match="search_reach_us needs"):
        tiny_config(split_dir, pairs={**pairs, "search_window_gt_interval": False, "max_search_density": 0.1,
                                      "search_reach_us": reach})


@pytest.mark.parametrize("min_region_frac", [0.0, 0.5])  # 0.5: the floor enlarges every region
def test_cached_edge_initialisation_equals_simulating_the_exact_region(split_dir, min_region_frac):
    from siamevent.crops import crop_region_events

    config = tiny_config(split_dir, data_split="train", pairs={"edge_init": True, "min_events": 1})
    config = config.replace(model=config.model.replace(min_region_frac=min_region_frac))
    sampler = PairSampler(config)
    track = sampler.source.track_for(0, 0, np.random.default_rng(0))
    row, exemplar = 3, config.model.exemplar_size
    frame, box = track.frame(row), track.boxes[row]
    t_us = int(track.timestamps_us[row])
    cached = sampler._edge_events(track, row, frame, t_us)
    assert sampler._edge_events(track, row, frame, t_us) is cached  # simulated once per row
    rng = np.random.default_rng(5)
    for _ in range(4):
        region = sampler._augmented_region(track, box, exemplar, False, rng)
        direct = crop_region_events(_edge_init_events(frame, box, t_us, config.train.pairs.template_window_us,
                                                      region, exemplar), *region, exemplar)
        from_cache = crop_region_events(cached, *region, exemplar)
        assert len(direct) > 0
        for field in ("x", "y", "t", "p"):
            np.testing.assert_array_equal(getattr(from_cache, field), getattr(direct, field))


def test_pairs_and_tracker_sweep_the_edge_initialisation_alike(split_dir):
    """PairConfig.edge_init_min_shift_px reaches the pairs' templates as TrackerConfig's reaches the tracker's."""
    from siamevent.simulator import target_edge_events

    config = tiny_config(split_dir, data_split="train", pairs={"edge_init": True, "min_events": 1,
                                                               "edge_init_min_shift_px": 3.0})
    sampler = PairSampler(config)
    track = sampler.source.track_for(0, 0, np.random.default_rng(0))
    row = 3
    frame, box, t_us = track.frame(row), track.boxes[row], int(track.timestamps_us[row])
    floored = sampler._edge_events(track, row, frame, t_us)
    paper = PairSampler(tiny_config(split_dir, data_split="train", pairs={"edge_init": True, "min_events": 1}))
    assert len(floored) > len(paper._edge_events(track, row, frame, t_us))
    whole = target_edge_events(frame, box, t_us, duration_us=config.train.pairs.template_window_us,
                               min_shift_px=3.0)
    x, y, w, h = (float(v) for v in box)
    inside = lambda e: e.events[(e.x >= x) & (e.x < x + w) & (e.y >= y) & (e.y < y + h)]  # noqa: E731
    # simulated on the region's sub-image, the target's own events equal the whole frame's
    np.testing.assert_array_equal(inside(floored), inside(whole))
    with pytest.raises(ConfigError, match="edge_init_min_shift_px"):
        tiny_config(split_dir, pairs={"edge_init_min_shift_px": -1.0})


def test_input_normalisations():
    x = torch.rand(2, 4, 15, 15) * (torch.rand(2, 4, 15, 15) > 0.7)
    mean = normalize_crops(x, "mean")
    torch.testing.assert_close(normalize_crops(7.0 * x, "mean"), mean)  # density-free scale
    occupied = x.abs().sum(1) > 0
    assert mean.abs().sum(1)[occupied].mean().item() == pytest.approx(x.shape[1], rel=1e-4)
    torch.testing.assert_close(normalize_crops(x, "log"), torch.log1p(x))
    torch.testing.assert_close(normalize_crops(-x, "log"), -torch.log1p(x))
    assert torch.equal(normalize_crops(x, "none"), x)
    assert torch.equal(normalize_crops(torch.zeros(1, 2, 3, 3), "mean"), torch.zeros(1, 2, 3, 3))
    with pytest.raises(ConfigError, match="input_norm"):
        ModelConfig(representation="frames", input_norm="log")


def frames_checkpoint(split_dir: Path, path: Path, seed: int) -> tuple[SiamEventNet, Path]:
    """A random frames network (SiamFC's input) of the tiny crops, saved at ``path``."""
    config = tiny_config(split_dir).replace(model=ModelConfig(
        representation="frames", exemplar_size=95, instance_size=127, width_mult=0.25))
    torch.manual_seed(seed)
    net = SiamEventNet(config.model)
    return net, save_checkpoint(path, net, config)


def test_init_backbone_transfers_a_frames_network_into_an_event_network(split_dir, tmp_path):
    from siamevent.training.trainer import _load_backbone

    frames_net, path = frames_checkpoint(split_dir, tmp_path / "frames.pt", seed=3)
    event_net = SiamEventNet(tiny_config(split_dir).model)
    fresh = _load_backbone(event_net, str(path))
    assert fresh == []  # every tensor came from the checkpoint, conv1 adapted
    source, target = frames_net.state_dict(), event_net.state_dict()
    conv1 = "backbone.conv1.0.weight"
    expected = source[conv1].mean(1, keepdim=True).expand_as(target[conv1]) * 3 / target[conv1].shape[1]
    torch.testing.assert_close(target[conv1], expected)
    for name, tensor in target.items():
        if name != conv1:
            assert torch.equal(tensor, source[name]), name


def test_init_backbone_gives_a_signed_representation_the_frames_filters_with_each_polaritys_sign(split_dir, tmp_path):
    """decay2's [OFF, ON] channels hold a signed image: conv1 starts as the frames filter on ON - OFF."""
    from siamevent.training.trainer import _load_backbone

    _, path = frames_checkpoint(split_dir, tmp_path / "frames.pt", seed=4)
    counts = SiamEventNet(tiny_config(split_dir).model.replace(representation="count2"))
    leaky = SiamEventNet(tiny_config(split_dir).model.replace(representation="decay2"))
    assert _load_backbone(counts, str(path)) == [] and _load_backbone(leaky, str(path)) == []
    conv1 = "backbone.conv1.0.weight"
    unsigned, signed = counts.state_dict()[conv1], leaky.state_dict()[conv1]
    torch.testing.assert_close(signed[:, 1], unsigned[:, 1])
    torch.testing.assert_close(signed[:, 0], -unsigned[:, 0])


def test_a_frames_template_branch_is_trained_frozen_and_tracks_from_the_first_frame(split_dir, tmp_path):
    """template_input='frames': the template is the frame crop through the frames network's own
    backbone (copied whole, kept frozen, BatchNorm included); the search branch learns on events."""
    from siamevent.data.sequence import Sequence
    from siamevent.errors import TrackingError
    from siamevent.tracking.config import tracker_preset
    from siamevent.tracking.siamevent_tracker import SiamEventTracker
    from siamevent.training.trainer import _load_backbone, train

    frames_net, frames_path = frames_checkpoint(split_dir, tmp_path / "frames.pt", seed=4)
    config = tiny_config(split_dir, epochs=1, epoch_size=8, data_split="train", init_backbone=str(frames_path),
                         pairs={"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 200_000,
                                "min_events": 5})
    config = config.replace(model={**config.model.to_dict(), "template_input": "frames"})
    fresh_net = SiamEventNet(config.model)
    assert _load_backbone(fresh_net, str(frames_path)) == []
    pair = PairSampler(config).pair(0, 0)
    assert pair.template.shape == (3, 95, 95) and len(pair.search) >= 5  # an image crop, search events
    train(config, tmp_path / "run", progress=False)
    net, saved = load_model(tmp_path / "run" / "model.pt")
    assert saved.model.template_input == "frames"
    for name, tensor in frames_net.backbone.state_dict().items():
        assert torch.equal(net.template_backbone.state_dict()[name], tensor), name  # frozen
    assert not torch.equal(net.backbone.conv1[0].weight, frames_net.backbone.conv1[0].weight.mean(1, keepdim=True)
                           .expand_as(net.backbone.conv1[0].weight) * 3 / 2)  # the search branch learned

    tracker = SiamEventTracker(net, saved.model, tracker_preset("fast", template_update_rate=0.5))
    sequence = Sequence(split_dir / "seq2")
    first = SiamEventTracker(net, saved.model, tracker_preset("fast", template_update_rate=0.5))
    first.init_sequence(sequence, sequence.events(), sequence.init_box, int(sequence.timestamps_us[0]))
    result = tracker.track_sequence(sequence)
    assert result.info["template"] == "frame" and np.isfinite(result.boxes).all()
    assert tracker.num_updates > tracker.num_skipped  # located updates, and the frame's template stayed:
    torch.testing.assert_close(tracker.locator._template, first.locator._template)
    with pytest.raises(TrackingError, match="first frame"):
        tracker.init(sequence.events(), sequence.init_box, int(sequence.timestamps_us[0]))
    with pytest.raises(ConfigError, match="template_input"):
        ModelConfig(representation="frames", template_input="frames")


def test_frozen_layers_keep_their_start_weights_while_the_rest_and_batchnorm_statistics_learn(split_dir, tmp_path):
    from siamevent.training.trainer import train

    frames_net, frames_path = frames_checkpoint(split_dir, tmp_path / "frames.pt", seed=5)
    frozen = ("backbone.conv3", "backbone.conv4", "backbone.conv5")
    config = tiny_config(split_dir, epochs=1, epoch_size=8, data_split="train", init_backbone=str(frames_path),
                         frozen_layers=frozen)
    train(config, tmp_path / "run", progress=False)
    net, saved = load_model(tmp_path / "run" / "model.pt")
    assert saved.train.frozen_layers == frozen
    learned, start = net.state_dict(), frames_net.state_dict()
    for name, tensor in learned.items():
        if not name.startswith(frozen) or name.endswith("num_batches_tracked"):
            continue
        if name.endswith(("running_mean", "running_var")):
            assert not torch.equal(tensor, start[name]), name  # the statistics follow the event input
        else:
            assert torch.equal(tensor, start[name]), name
    assert not torch.equal(learned["backbone.conv2.0.weight"], start["backbone.conv2.0.weight"])
    with pytest.raises(ConfigError, match="no module 'backbone.conv9'.*backbone.conv1"):
        train(tiny_config(split_dir, frozen_layers=("backbone.conv9",)), tmp_path / "bad", progress=False)
    with pytest.raises(ConfigError, match="freezes the whole network"):
        train(tiny_config(split_dir, frozen_layers=("backbone", "head")), tmp_path / "bad2", progress=False)


def test_validation_logs_its_score_and_keeps_the_best_weights(split_dir, tmp_path):
    from siamevent.training.trainer import train

    config = tiny_config(split_dir, epochs=1, epoch_size=8, data_split="train", val_dir=str(split_dir),
                         val_split="val", val_every_steps=2)
    summary = train(config, tmp_path / "run", progress=False)
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    validated = [r for r in log if "val_success" in r]
    assert [r["step"] for r in validated] == [2, 4]
    assert all(set(r["val_sequences"]) == {"seq2"} and 0.0 <= r["val_success"] <= 1.0 for r in validated)
    best = max(validated, key=lambda r: r["val_success"])
    assert summary["best_val_step"] == best["step"]
    assert summary["best_val_success"] == pytest.approx(best["val_success"], abs=1e-4)
    net, _ = load_model(tmp_path / "run" / "best.pt")
    assert net.config == config.model


def test_kept_validation_checkpoints_hold_the_weights_of_each_validated_step(split_dir, tmp_path):
    from siamevent.training.trainer import train

    config = tiny_config(split_dir, epochs=1, epoch_size=8, data_split="train", val_dir=str(split_dir),
                         val_split="val", val_every_steps=2, keep_val_checkpoints=True)
    summary = train(config, tmp_path / "run", progress=False)
    kept = sorted(p.name for p in (tmp_path / "run" / "val").glob("*.pt"))
    assert kept == ["step_0000002.pt", "step_0000004.pt"]
    for saved, kept_path in (("model.pt", "step_0000004.pt"), ("best.pt", f"step_{summary['best_val_step']:07d}.pt")):
        expected = load_model(tmp_path / "run" / saved)[0].state_dict()
        for name, tensor in load_model(tmp_path / "run" / "val" / kept_path)[0].state_dict().items():
            assert torch.equal(tensor, expected[name]), (saved, name)


def test_a_diverging_loss_stops_training_and_writes_no_final_weights(split_dir, tmp_path, monkeypatch):
    from siamevent.training import trainer

    calls = {"n": 0}
    real_loss = trainer.balanced_logistic_loss

    def loss_turning_nan(responses, radius, negatives=None, sigma=0.0):
        calls["n"] += 1
        loss = real_loss(responses, radius, negatives, sigma)
        return loss * float("nan") if calls["n"] == 3 else loss

    monkeypatch.setattr(trainer, "balanced_logistic_loss", loss_turning_nan)
    config = tiny_config(split_dir, epochs=1, epoch_size=8)
    with pytest.raises(TrainingDivergedError, match="step 3"):
        trainer.train(config, tmp_path / "run", progress=False)
    assert not (tmp_path / "run" / "model.pt").exists()
    payload = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    assert payload["trainer"]["global_step"] == 2  # the step-2 checkpoint, before the NaN
    assert all(torch.isfinite(v).all() for v in payload["model"].values() if v.is_floating_point())


def test_train_cli_split_and_validation_flags(split_dir, tmp_path, capsys):
    from siamevent.cli import main

    config = tiny_config(split_dir, epochs=1, epoch_size=4)
    config.save(tmp_path / "tiny.json")
    out = tmp_path / "run"
    code = main(["train", "--config", str(tmp_path / "tiny.json"), "--out", str(out), "--data", str(split_dir),
                 "--split", "train", "--val", str(split_dir), "--val-split", "val", "--val-every", "1",
                 "--val-tracker-set", "max_search_density=0", "--val-protocol", "tre", "--val-segments", "2",
                 "--no-progress"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "best validation success" in printed and (out / "best.pt").is_file()
    saved = json.loads((out / "config.json").read_text())["train"]
    assert (saved["data_split"], saved["val_split"], saved["val_every_steps"]) == ("train", "val", 1)
    assert saved["val_tracker_set"] == ["max_search_density=0"]
    assert (saved["val_protocol"], saved["val_segments"]) == ("tre", 2)
    validated = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert all(0.0 <= r["val_ope_success"] <= 1.0 for r in validated if "val_success" in r)
    assert main(["train", "--config", str(tmp_path / "tiny.json"), "--out", str(tmp_path / "z"), "--val",
                 str(split_dir), "--val-segments", "0"]) == 1
    assert "val_segments=0 must be at least 1" in capsys.readouterr().err
    assert main(["train", "--config", str(tmp_path / "tiny.json"), "--out", str(tmp_path / "y"), "--val",
                 str(split_dir), "--val-tracker-set", "max_search_densty=0"]) == 1
    assert "max_search_densty" in capsys.readouterr().err
    assert main(["train", "--config", "fast", "--out", str(tmp_path / "x"), "--split", "train"]) == 1
    assert "--split NAME needs --data DIR" in capsys.readouterr().err



def test_checkpoints_carry_a_checksum_verified_on_load_and_refuse_nan_weights(tmp_path):
    from siamevent.errors import CheckpointError
    from siamevent.training.checkpoint import read_checkpoint
    from siamevent.training.config import preset

    config = preset("fast")
    net = SiamEventNet(config.model)
    path = save_checkpoint(tmp_path / "model.pt", net, config)
    assert len(read_checkpoint(path)["checksum"]) == 64
    payload = torch.load(path, weights_only=True)
    payload["model"]["head.bias"] += 1.0  # a flipped value the zip container does not notice
    torch.save(payload, tmp_path / "edited.pt")
    with pytest.raises(CheckpointError, match="checksum"):
        read_checkpoint(tmp_path / "edited.pt")
    with torch.no_grad():
        net.head.bias.fill_(float("nan"))
    with pytest.raises(CheckpointError, match="NaN"):
        save_checkpoint(tmp_path / "nan.pt", net, config)
    assert not (tmp_path / "nan.pt").exists()


def test_distillation_pulls_event_features_toward_a_frozen_frames_network(split_dir, tmp_path):
    from siamevent.training.trainer import train

    frames_model = ModelConfig(representation="frames", exemplar_size=95, instance_size=127, width_mult=0.25)
    frames_config = tiny_config(split_dir).replace(model=frames_model)
    torch.manual_seed(4)
    teacher = SiamEventNet(frames_model)
    teacher_path = save_checkpoint(tmp_path / "teacher.pt", teacher, frames_config)
    before = {k: v.clone() for k, v in teacher.state_dict().items()}

    config = tiny_config(split_dir, epochs=1, epoch_size=4, distill_from=str(teacher_path), distill_weight=0.5,
                         pairs={"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US,
                                "min_events": 5})
    sampler = PairSampler(config)
    pair = sampler.pair(0, 0)
    assert pair.template_image.shape == (3, 95, 95) and pair.search_image.shape == (3, 127, 127)

    from siamevent.training.pairs import collate_pairs
    from siamevent.training.trainer import PairForward

    forward = PairForward(SiamEventNet(config.model), teacher).train()
    responses, terms = forward(collate_pairs([sampler.pair(0, i) for i in range(2)]))
    assert responses.shape[0] == 2 and list(terms) == ["distill"] and terms["distill"].item() > 0
    assert not teacher.training and all(p.grad is None for p in teacher.parameters())
    # in eval mode the teacher's BatchNorm statistics are not moved by the student's batches
    assert all(torch.equal(before[k], v) for k, v in teacher.state_dict().items())

    train(config, tmp_path / "run", progress=False)
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    assert len(log) == 2 and all(np.isfinite(r["distill"]) and r["distill"] > 0 for r in log)

    event_teacher = config.replace(train=config.train.replace(distill_from=str(tmp_path / "run" / "model.pt")))
    with pytest.raises(ConfigError, match="a frames network is needed"):
        train(event_teacher, tmp_path / "bad", progress=False)


def test_response_distillation_is_the_kl_divergence_from_the_teachers_maps(split_dir):
    from siamevent.training.losses import response_distillation_loss
    from siamevent.training.pairs import collate_pairs
    from siamevent.training.trainer import PairForward

    teacher_logits = torch.randn(2, 1, 5, 5) * 3
    assert response_distillation_loss(teacher_logits, teacher_logits).item() == pytest.approx(0.0, abs=1e-6)
    assert response_distillation_loss(teacher_logits + 1.0, teacher_logits).item() > 0
    p, q = torch.sigmoid(torch.tensor(0.3)), torch.sigmoid(torch.tensor(-1.2))
    kl = q * torch.log(q / p) + (1 - q) * torch.log((1 - q) / (1 - p))
    assert response_distillation_loss(torch.full((1, 1, 1, 1), 0.3), torch.full((1, 1, 1, 1), -1.2)).item() \
        == pytest.approx(kl.item(), rel=1e-5)

    frames_model = ModelConfig(representation="frames", exemplar_size=95, instance_size=127, width_mult=0.25)
    torch.manual_seed(5)
    teacher = SiamEventNet(frames_model)
    config = tiny_config(split_dir, distill_target="response",
                         pairs={"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US,
                                "min_events": 5})
    config = config.replace(train=config.train.replace(distill_from="unused-here"))
    sampler = PairSampler(config)
    batch = collate_pairs([sampler.pair(0, i) for i in range(2)])
    student = SiamEventNet(config.model)
    responses, terms = PairForward(student, teacher, distill_target="response").train()(batch)
    with torch.no_grad():
        expected = teacher(batch["template_image"], batch["search_image"])
    assert list(terms) == ["distill"]
    torch.testing.assert_close(terms["distill"], response_distillation_loss(responses, expected))


def test_response_distillation_takes_a_teacher_of_another_width_and_features_do_not(split_dir, tmp_path):
    """A wider student (experiments/widen_network.py) learns from the shipped narrow frames network:
    responses align at any width, conv5 features only at the same width."""
    from siamevent.training.trainer import train

    frames_model = ModelConfig(representation="frames", exemplar_size=95, instance_size=127, width_mult=0.25)
    teacher_path = save_checkpoint(tmp_path / "teacher.pt", SiamEventNet(frames_model),
                                   tiny_config(split_dir).replace(model=frames_model))
    pairs = {"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US, "min_events": 5}
    config = tiny_config(split_dir, epochs=1, epoch_size=4, distill_from=str(teacher_path), distill_target="response",
                         pairs=pairs)
    wide = config.replace(model=config.model.replace(width_mult=0.5))
    train(wide, tmp_path / "wide", progress=False)
    log = [json.loads(line) for line in (tmp_path / "wide" / "train_log.jsonl").read_text().splitlines()]
    assert len(log) == 2 and all(r["distill"] > 0 for r in log)
    features = wide.replace(train=wide.train.replace(distill_target="features"))
    with pytest.raises(ConfigError, match="the features must align"):
        train(features, tmp_path / "features", progress=False)


def test_widen_network_doubles_every_layer_and_keeps_the_responses(split_dir, tmp_path):
    import subprocess
    import sys

    frames_model = ModelConfig(representation="frames", exemplar_size=95, instance_size=127, width_mult=0.25)
    torch.manual_seed(7)
    narrow = SiamEventNet(frames_model)
    for module in narrow.modules():  # BatchNorm statistics other than the fresh 0 / 1
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.2, 0.2)
            module.running_var.uniform_(0.5, 2.0)
            module.bias.data.uniform_(-0.3, 0.3)
    path = save_checkpoint(tmp_path / "narrow.pt", narrow, tiny_config(split_dir).replace(model=frames_model))
    script = Path(__file__).resolve().parents[1] / "experiments" / "widen_network.py"
    run = subprocess.run([sys.executable, str(script), "--out", str(tmp_path / "wide.pt"), str(path)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    wide, config = load_model(tmp_path / "wide.pt")
    assert config.model.width_mult == 0.5
    assert [wide.backbone.get_submodule(f"conv{i}")[0].out_channels for i in range(1, 6)] == [48, 128, 192, 192, 128]
    narrow.eval()
    z, x = torch.rand(1, 3, 95, 95), torch.rand(1, 3, 127, 127)
    with torch.no_grad():
        torch.testing.assert_close(wide(z, x), narrow(z, x), rtol=1e-4, atol=1e-5)
    # conv2's old channels 0..31 are copied to 0..31 and 32..63: conv3 splits each weight between the
    # copies unequally (or training could never tell them apart), their sum being the old weight
    first, second = wide.backbone.conv3[0].weight[0, :32], wide.backbone.conv3[0].weight[0, 32:64]
    assert not torch.allclose(first, second)
    torch.testing.assert_close(first + second, narrow.backbone.conv3[0].weight[0, :32])


def test_response_and_feature_distillation_together(split_dir, tmp_path):
    from siamevent.training.losses import feature_distillation_loss
    from siamevent.training.pairs import collate_pairs
    from siamevent.training.trainer import PairForward, train

    with pytest.raises(ConfigError, match="needs distill_target='response'"):
        tiny_config(split_dir, distill_feature_weight=0.1)
    frames_model = ModelConfig(representation="frames", exemplar_size=95, instance_size=127, width_mult=0.25)
    torch.manual_seed(6)
    teacher = SiamEventNet(frames_model)
    teacher_path = save_checkpoint(tmp_path / "teacher.pt", teacher, tiny_config(split_dir).replace(model=frames_model))
    config = tiny_config(split_dir, epochs=1, epoch_size=4, distill_from=str(teacher_path), distill_target="response",
                         distill_feature_weight=0.1,
                         pairs={"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US,
                                "min_events": 5})
    batch = collate_pairs([PairSampler(config).pair(0, i) for i in range(2)])
    student = SiamEventNet(config.model)
    _, terms = PairForward(student, teacher, distill_target="response", feature_weight=0.1).train()(batch)
    assert list(terms) == ["distill", "distill_features"]
    with torch.no_grad():
        z = student.embed_crops(batch["template"], config.model.exemplar_size, batch["template_windows"])
        x = student.embed_crops(batch["search"], config.model.instance_size, batch["search_windows"])
        expected = 0.5 * (feature_distillation_loss(student.template_features(z), teacher.features(batch["template_image"]))
                          + feature_distillation_loss(student.features(x), teacher.features(batch["search_image"])))
    torch.testing.assert_close(terms["distill_features"], expected)

    train(config, tmp_path / "run", progress=False)
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    assert len(log) == 2 and all(r["distill"] > 0 and r["distill_features"] > 0 for r in log)


def test_validation_with_edge_init_then_forked_loader_workers_in_the_next_epoch(split_dir, tmp_path):
    """Validation runs the simulator (numba parallel loops) in the training process; the next
    epoch forks its data-loader worker, whose edge initialisation runs the simulator again.
    Under numba's OpenMP layer that worker terminated and killed the run."""
    import os
    import subprocess
    import sys

    config = tiny_config(split_dir, epochs=2, epoch_size=4, num_workers=1, num_threads=2, data_split="train",
                         val_dir=str(split_dir), val_split="val", val_every_steps=2,
                         pairs={"edge_init": True, "min_events": 1, "max_gap_us": 60_000})
    config.save(tmp_path / "tiny.json")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    result = subprocess.run(
        [sys.executable, "-m", "siamevent.cli", "train", "--config", str(tmp_path / "tiny.json"),
         "--out", str(tmp_path / "run"), "--no-progress"],
        capture_output=True, text=True, timeout=300, env=env,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "trained 4 steps" in result.stdout


def test_validator_applies_its_tracker_overrides(split_dir):
    from siamevent.training.validation import Validator

    net = SiamEventNet(tiny_config(split_dir).model).eval()
    capped = Validator(str(split_dir), "val", "fast")._tracker(net)
    uncapped = Validator(str(split_dir), "val", "fast", ("max_search_density=0", "num_scales=3"))._tracker(net)
    assert capped.config.max_search_density == 0.15 and capped.config.num_scales == 1
    assert uncapped.config.max_search_density == 0.0 and uncapped.config.num_scales == 3


def test_tre_validation_scores_what_evaluate_scores_with_the_same_weights(split_dir, tmp_path):
    from siamevent.evaluation.experiment import run_experiment
    from siamevent.evaluation.protocol import Protocol
    from siamevent.training.validation import Validator

    config = tiny_config(split_dir)
    torch.manual_seed(3)
    net = SiamEventNet(config.model).eval()
    weights = save_checkpoint(tmp_path / "model.pt", net, config)
    tre = Protocol("tre", 3)
    validated = Validator(str(split_dir), "val", "fast", protocol=tre)(net)
    evaluated = run_experiment(split_dir, ["siamevent"], tmp_path / "eval", workers=1, sequences=["seq2"],
                               tracker_options={"siamevent": {"weights": str(weights)}}, progress=False,
                               protocol=tre)
    scores = evaluated.trackers["siamevent"]
    assert validated.success == pytest.approx(scores.overall.success_score)
    assert validated.one_pass_success == pytest.approx(scores.one_pass["seq2"].success_score)
    assert len(json.loads((tmp_path / "eval" / "results.json").read_text())["protocol"]["starts"]["seq2"]) == 3
    assert Validator(str(split_dir), "val", "fast")(net).one_pass_success is None


def test_procedural_fraction_mixes_generated_scenes_into_dataset_pairs(split_dir):
    config = tiny_config(split_dir, data_split="train", procedural_fraction=0.5,
                         scene={"width": 96, "height": 72, "duration_us": 200_000, "render_fps": 250.0})
    sampler = PairSampler(config)
    names = [sampler.pair(0, i).sequence for i in range(12)]
    assert any(n.startswith("scene-") for n in names) and any(n in ("seq0", "seq1") for n in names)
    assert names == [PairSampler(config).pair(0, i).sequence for i in range(12)]  # deterministic
    with pytest.raises(ConfigError, match="procedural_fraction"):
        tiny_config(split_dir, procedural_fraction=1.5)
    with pytest.raises(ConfigError, match="needs source='dataset'"):
        tiny_config(split_dir, procedural_fraction=0.5, source="generator")


def test_train_cli_applies_data_before_settings_that_need_it(split_dir):
    import argparse

    from siamevent.cli.train import build_config, register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["train", "--config", "fast", "--out", "x", "--data", str(split_dir),
                              "--set", "train.procedural_fraction=0.5"])
    config = build_config(args)
    assert (config.train.source, config.train.procedural_fraction) == ("dataset", 0.5)


def test_precomputed_edge_initialisation_gives_the_same_pairs(split_dir):
    pairs = {"edge_init": True, "min_events": 1, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US}
    lazy = PairSampler(tiny_config(split_dir, data_split="train", pairs=pairs))
    eager = PairSampler(tiny_config(split_dir, data_split="train", pairs={**pairs, "precompute_edge_init": True}))
    first = eager.pair(0, 0)
    # the first pair of a sequence simulated every valid row of it
    assert len(eager._edge_cache) == 16 and eager._warmed == {first.sequence}
    for index in range(6):
        a, b = lazy.pair(0, index), eager.pair(0, index)
        assert a.sequence == b.sequence and a.template_window == b.template_window
        for field in ("x", "y", "t", "p"):
            np.testing.assert_array_equal(getattr(a.template, field), getattr(b.template, field))
            np.testing.assert_array_equal(getattr(a.search, field), getattr(b.search, field))


def _assert_forward_mirrors(sampler: PairSampler, axis: int) -> dict:
    """The training forward of two of ``sampler``'s pairs (every one mirrored along ``axis``) is the
    network's on the embedded crops mirrored so; returns their batch."""
    from siamevent.training.pairs import collate_pairs
    from siamevent.training.trainer import PairForward

    batch = collate_pairs([sampler.pair(0, i) for i in range(2)])
    net = SiamEventNet(sampler.config.model).eval()
    z = net.embed_crops(batch["template"], net.config.exemplar_size, batch["template_windows"])
    x = net.embed_crops(batch["search"], net.config.instance_size, batch["search_windows"])
    torch.testing.assert_close(PairForward(net).eval()(batch), net(z.flip(axis), x.flip(axis)))
    return batch


def test_flip_and_search_event_dropout_augment_pairs_and_nothing_else(split_dir):
    pairs = {"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US, "min_events": 5}
    plain = PairSampler(tiny_config(split_dir, data_split="train", pairs=pairs))
    augmented = PairSampler(tiny_config(split_dir, data_split="train",
                                        pairs={**pairs, "flip_prob": 1.0, "search_event_dropout": 0.5}))
    for index in range(6):
        a, b = plain.pair(0, index), augmented.pair(0, index)
        assert not a.flip and b.flip
        assert (a.sequence, a.search_window, a.template_window) == (b.sequence, b.search_window, b.template_window)
        np.testing.assert_array_equal(a.template.t, b.template.t)  # the template is untouched
        assert 0.5 * len(a.search) - 20 <= len(b.search) <= len(a.search)
        kept = np.isin(a.search.t, b.search.t)  # a subset, in order
        assert np.all(np.diff(b.search.t) >= 0) and kept.sum() >= len(b.search)
    _assert_forward_mirrors(augmented, axis=-1)
    with pytest.raises(ConfigError, match="flip_prob"):
        tiny_config(split_dir, pairs={"flip_prob": 1.5})


def test_vertical_flip_and_time_reversal_augment_pairs_and_nothing_else(split_dir):
    pairs = {"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US, "min_events": 5}
    plain = PairSampler(tiny_config(split_dir, data_split="train", pairs=pairs))
    augmented = PairSampler(tiny_config(split_dir, data_split="train",
                                        pairs={**pairs, "vflip_prob": 1.0, "time_reversal_prob": 1.0}))
    for index in range(6):
        a, b = plain.pair(0, index), augmented.pair(0, index)
        assert not a.flip_vertical and b.flip_vertical and not b.flip
        assert (a.sequence, a.search_window, a.template_window) == (b.sequence, b.search_window, b.template_window)
        for crop, reversed_crop, (t0, t1) in ((a.template, b.template, a.template_window),
                                              (a.search, b.search, a.search_window)):
            # the same events, last first, polarity inverted and time mirrored inside the window
            np.testing.assert_array_equal(reversed_crop.x, crop.x[::-1])
            np.testing.assert_array_equal(reversed_crop.y, crop.y[::-1])
            np.testing.assert_array_equal(reversed_crop.p, 1 - crop.p[::-1])
            np.testing.assert_array_equal(reversed_crop.t, t0 + t1 - crop.t[::-1])
            assert np.all(np.diff(reversed_crop.t) >= 0) and t0 <= reversed_crop.t.min() <= reversed_crop.t.max() <= t1
    batch = _assert_forward_mirrors(augmented, axis=-2)
    assert batch["vertical_flips"] == [True, True] and batch["flips"] == [False, False]
    # half the pairs, drawn after everything else: the other pairs are those of a run without it
    half = PairSampler(tiny_config(split_dir, data_split="train", pairs={**pairs, "time_reversal_prob": 0.5}))
    reversed_count = 0
    for index in range(12):
        a, c = plain.pair(0, index), half.pair(0, index)
        assert a.search_window == c.search_window
        reversed_count += not np.array_equal(a.search.p, c.search.p)
    assert 0 < reversed_count < 12
    for name in ("vflip_prob", "time_reversal_prob"):
        with pytest.raises(ConfigError, match=name):
            tiny_config(split_dir, pairs={name: -0.1})


def test_event_template_fraction_takes_the_template_from_the_events_and_leaves_the_rest(split_dir):
    pairs = {"edge_init": True, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US, "min_events": 1}
    edge = PairSampler(tiny_config(split_dir, data_split="train", pairs=pairs))
    events = PairSampler(tiny_config(split_dir, data_split="train", pairs={**pairs, "event_template_fraction": 1.0}))
    no_edge = PairSampler(tiny_config(split_dir, data_split="train", pairs={**pairs, "edge_init": False}))
    for index in range(4):
        a, b, c = edge.pair(0, index), events.pair(0, index), no_edge.pair(0, index)
        assert (a.sequence, a.search_window, a.template_window) == (b.sequence, b.search_window, b.template_window)
        np.testing.assert_array_equal(a.search.t, b.search.t)
        for field in ("x", "y", "t", "p"):  # the events before the template time, as without edge init
            np.testing.assert_array_equal(getattr(b.template, field), getattr(c.template, field))
        assert not np.array_equal(a.template.t, b.template.t)
    with pytest.raises(ConfigError, match="event_template_fraction"):
        tiny_config(split_dir, pairs={"event_template_fraction": 1.5})


def test_negative_pairs_search_away_from_the_target_and_label_every_cell_background(split_dir):
    from siamevent.training.losses import balanced_logistic_loss
    from siamevent.training.pairs import collate_pairs

    pairs = {"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US, "min_events": 1,
             "negative_fraction": 0.5}
    sampler = PairSampler(tiny_config(split_dir, data_split="train", pairs=pairs))
    drawn = [sampler.pair(0, index) for index in range(16)]
    negatives = [p for p in drawn if p.negative]
    assert 0 < len(negatives) < len(drawn)
    batch = collate_pairs(drawn[:4])
    assert batch["negatives"] == [p.negative for p in drawn[:4]]
    responses = torch.zeros(2, 1, 15, 15)
    responses[:, :, 7, 7] = 5.0  # a confident peak at the centre of both maps
    positive_only = balanced_logistic_loss(responses, 3.0)
    with_negative = balanced_logistic_loss(responses, 3.0, [False, True])
    assert with_negative > positive_only  # the second map's centre peak is now a false alarm
    with pytest.raises(ConfigError, match="negative_fraction"):
        tiny_config(split_dir, pairs={"negative_fraction": 1.0})


def test_other_target_negatives_search_another_sequences_target_at_its_own_interval(split_dir):
    from siamevent.crops import crop_region_events

    pairs = {"edge_init": False, "search_window_gt_interval": True, "max_gap_us": 10 * ROW_US, "min_events": 1,
             "negative_fraction": 0.5, "negative_source": "other_target", "max_shift_px": 0.0, "max_stretch": 0.0}
    sampler = PairSampler(tiny_config(split_dir, data_split="train", pairs=pairs))
    dataset = Dataset(split_dir, split="train")
    drawn = [sampler.pair(0, index) for index in range(16)]
    negatives = [p for p in drawn if p.negative]
    assert 0 < len(negatives) < len(drawn)
    for pair in negatives:
        other = next(s for s in dataset if s.path.name != pair.sequence)  # two train sequences: the other one
        row = int(np.searchsorted(other.timestamps_us, pair.search_window[1]))
        assert other.timestamps_us[row] == pair.search_window[1]  # the window ends at one of its GT rows
        assert pair.search_window[0] == other.timestamps_us[row - 1]  # and is the interval before it
        x, y, w, h = other.groundtruth[row]
        assert pair.search.region[:2] == pytest.approx((x + w / 2.0, y + h / 2.0))  # centred on its target
        expected = crop_region_events(other.events(), *pair.search.region, 127, t0=pair.search_window[0] + 1,
                                      t1=pair.search_window[1])
        np.testing.assert_array_equal(pair.search.t, expected.t)
    background = PairSampler(tiny_config(split_dir, data_split="train", pairs={**pairs, "negative_fraction": 0.0}))
    assert [p.sequence for p in drawn if not p.negative] == [
        background.pair(0, i).sequence for i, p in enumerate(drawn) if not p.negative]
    with pytest.raises(ConfigError, match="negative_source"):
        ExperimentConfig().replace(train={"pairs": {"negative_source": "other_target"}})


def test_a_negative_region_never_overlaps_the_target():
    from siamevent.training.pairs import _region_without

    rng = np.random.default_rng(0)
    box = (100.0, 60.0, 20.0, 30.0)
    for _ in range(200):
        region = _region_without(box, (0.0, 0.0, 80.0, 90.0), 320, 180, rng)
        if region is None:
            continue
        cx, cy, rw, rh = region
        apart_x = abs(cx - 110.0) > (rw + 20.0) / 2
        apart_y = abs(cy - 75.0) > (rh + 30.0) / 2
        assert apart_x or apart_y
    assert _region_without(box, (0.0, 0.0, 640.0, 360.0), 320, 180, rng) is None  # no room on this sensor


def test_a_hung_loader_worker_ends_training_with_a_resumable_error(split_dir, tmp_path, monkeypatch):
    import time as time_module

    import cv2

    from siamevent.errors import TrainingError
    from siamevent.training import pairs, trainer

    config = tiny_config(split_dir, epochs=1, epoch_size=8, num_workers=1, data_split="train")
    original = pairs.PairDataset.__getitem__

    def hang_after_two_batches(self, item):
        if (item[1] if isinstance(item, tuple) else item) >= 4:
            time_module.sleep(30)
        return original(self, item)

    monkeypatch.setattr(pairs.PairDataset, "__getitem__", hang_after_two_batches)  # forked into the worker
    monkeypatch.setattr(trainer, "LOADER_TIMEOUT_S", 2.0)
    threads = cv2.getNumThreads()
    try:
        with pytest.raises(TrainingError, match="no batch in 2 s .*--resume"):
            trainer.train(config, tmp_path / "run", progress=False)
        assert cv2.getNumThreads() == 1  # OpenCV sequential: no pool for the worker to inherit
    finally:
        cv2.setNumThreads(threads)
    assert (tmp_path / "run" / "last.pt").is_file() and not (tmp_path / "run" / "model.pt").exists()


def test_combined_simulations_train_on_every_realisation_and_share_their_frames(tmp_path):
    import subprocess
    import sys

    from siamevent.training.pairs import DatasetSource

    video = tmp_path / "video"
    video.mkdir()
    sets = []
    for tag in ("c15", "c22"):
        root = tmp_path / tag
        sequence = write_sequence(root / "clip", seed=3)
        meta = json.loads((sequence.path / "meta.json").read_text())
        meta["source"] = {"kind": "folder", "path": str(video), "frames_dir": str(video)}
        (sequence.path / "meta.json").write_text(json.dumps(meta))
        (root / "splits.json").write_text(json.dumps({"train": ["clip"]}))
        sets.append(root)
    out = tmp_path / "combined"
    script = Path(__file__).resolve().parents[1] / "experiments" / "combine_datasets.py"
    run = subprocess.run([sys.executable, str(script), "--out", str(out), str(sets[0]), f"c22={sets[1]}"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert Dataset(out, split="train").names == ["clip", "clip@c22"]
    assert (out / "clip@c22").resolve() == (sets[1] / "clip").resolve()
    config = tiny_config(out, data_split="train", pairs={"edge_init": True, "min_events": 5})
    source = DatasetSource(config, out, split="train")
    first, second = source.track(0), source.track(1)
    assert first.frames is second.frames  # one video's frames decoded once for both realisations
    assert first.events is not second.events
    again = subprocess.run([sys.executable, str(script), "--out", str(out), str(sets[0])],
                           capture_output=True, text=True)
    assert again.returncode == 2 and "exists" in again.stderr
