"""The track / demo / render / export-onnx commands (stable CLI contract)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from siamevent.cli import main
from siamevent.data.sequence import Sequence, read_boxes, write_timestamps_us
from siamevent.events.io import write_events
from siamevent.models import SiamEventNet
from siamevent.tracking import pretrained
from siamevent import pipelines as runner
from siamevent.training.checkpoint import save_checkpoint
from siamevent.training.config import ExperimentConfig
from test_tracker import SMALL_MODEL, moving_square


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A checkpoint of the small network, a sequence directory and a plain event file."""
    root = tmp_path_factory.mktemp("cli")
    torch.manual_seed(0)
    weights = save_checkpoint(root / "weights" / "model.pt", SiamEventNet(SMALL_MODEL),
                              ExperimentConfig(name="test", model=SMALL_MODEL))
    stream, boxes, ts = moving_square(num_steps=5)
    sequence = Sequence.create(root / "seq", stream, boxes, ts, {"source": "test"})
    events_file = root / "events.h5"
    write_events(stream, events_file)
    write_timestamps_us(root / "ts.txt", ts)
    return {"root": root, "weights": weights, "sequence": sequence, "events": events_file,
            "timestamps": root / "ts.txt", "boxes": boxes, "ts": ts}


def test_track_sequence_defaults_and_json(workdir, tmp_path, capsys):
    out = tmp_path / "boxes.txt"
    rc = main(["track", str(workdir["sequence"].path), "--weights", str(workdir["weights"]),
               "--out", str(out), "--json"])
    assert rc == 0
    lines = capsys.readouterr().out.strip().splitlines()
    summary = json.loads(lines[-1])
    assert summary["frames"] == len(workdir["ts"]) and summary["out"] == str(out)
    assert summary["seconds"] > 0 and summary["fps"] > 0
    assert 0.0 <= summary["success"] <= 1.0
    assert "frames in" in lines[0] and "fps" in lines[0]
    boxes = read_boxes(out)
    assert boxes.shape == (len(workdir["ts"]), 4)
    np.testing.assert_allclose(boxes[0], workdir["boxes"][0], atol=0.01)


def test_track_event_file_with_timestamps_and_video(workdir, tmp_path, capsys):
    out, video = tmp_path / "boxes.txt", tmp_path / "track.mp4"
    rc = main(["track", str(workdir["events"]), "--init", "40,30,20,20", "--timestamps", str(workdir["timestamps"]),
               "--out", str(out), "--weights", str(workdir["weights"]), "--config", "paper",
               "--video", str(video), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "success" not in summary  # a plain event file has no ground truth
    assert len(read_boxes(out)) == len(workdir["ts"])
    written = tmp_path / summary["video"].rsplit("/", 1)[-1]
    assert written.stat().st_size > 0


def test_track_every_ms(workdir, tmp_path, capsys):
    out = tmp_path / "boxes.txt"
    rc = main(["track", str(workdir["events"]), "--init", "40,30,20,20", "--every-ms", "25",
               "--out", str(out), "--weights", str(workdir["weights"]), "--backend", "onnx", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    stream = workdir["sequence"].events()
    expected = len(np.arange(stream.t_first, stream.t_last + 1, 25_000))
    assert summary["frames"] == expected == len(read_boxes(out))


def test_track_tracker_set_overrides_the_preset(workdir, tmp_path, capsys, monkeypatch):
    built = []
    original = runner.track_input

    def recording(*args, tracker, **kwargs):
        built.append(tracker.config)
        return original(*args, tracker=tracker, **kwargs)

    monkeypatch.setattr(runner, "track_input", recording)
    rc = main(["track", str(workdir["sequence"].path), "--weights", str(workdir["weights"]),
               "--out", str(tmp_path / "b.txt"), "--tracker-set", "num_scales=3",
               "--tracker-set", "max_search_density=0.15"])
    assert rc == 0 and (built[0].num_scales, built[0].max_search_density) == (3, 0.15)
    capsys.readouterr()
    for bad, needle in (("num_scale=3", "unknown key"), ("num_scales=many", "integer"), ("num_scales", "key=value")):
        rc = main(["track", str(workdir["sequence"].path), "--weights", str(workdir["weights"]),
                   "--out", str(tmp_path / "b.txt"), "--tracker-set", bad])
        err = capsys.readouterr().err.strip()
        assert rc == 1 and needle in err and len(err.splitlines()) == 1


def test_repeated_weights_track_and_evaluate_as_one_ensemble(workdir, tmp_path, capsys):
    from siamevent.tracking.siamevent_tracker import SiamEventTracker

    torch.manual_seed(1)
    second = save_checkpoint(tmp_path / "second.pt", SiamEventNet(SMALL_MODEL),
                             ExperimentConfig(name="test", model=SMALL_MODEL))
    pair = [str(workdir["weights"]), str(second)]
    out = tmp_path / "boxes.txt"
    assert main(["track", str(workdir["sequence"].path), "--weights", pair[0], "--weights", pair[1],
                 "--out", str(out)]) == 0
    expected = SiamEventTracker.from_pretrained("fast", weights=pair).track_sequence(workdir["sequence"]).boxes
    single = SiamEventTracker.from_pretrained("fast", weights=pair[0]).track_sequence(workdir["sequence"]).boxes
    assert not np.allclose(expected, single, atol=1e-3)  # the second network changes the track
    np.testing.assert_allclose(read_boxes(out), expected, atol=0.006)  # boxes.txt keeps 2 decimals
    rc = main(["evaluate", "--dataset", str(workdir["sequence"].path.parent), "--trackers", "siamevent",
               "--weights", pair[0], "--weights", pair[1], "--out", str(tmp_path / "eval"), "--workers", "1"])
    assert rc == 0
    settings = json.loads((tmp_path / "eval" / "evaluate_settings.json").read_text())
    assert [w["file"] for w in settings["tracker_options"]["siamevent"]["weights"]] == pair
    np.testing.assert_allclose(read_boxes(tmp_path / "eval" / "siamevent" / "seq.txt"), expected, atol=0.006)
    capsys.readouterr()
    rc = main(["track", str(workdir["sequence"].path), "--weights", pair[0], "--weights", pair[1],
               "--backend", "onnx", "--out", str(tmp_path / "onnx.txt")])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and "torch backend" in err and len(err.splitlines()) == 1


def test_track_errors_are_one_line(workdir, tmp_path, capsys, monkeypatch):
    bad_ts = tmp_path / "bad.txt"
    bad_ts.write_text("0\n20000\n10000\n")
    cases = [
        (["track", str(workdir["events"]), "--init", "40,30,20,20", "--timestamps", str(bad_ts)], "increase"),
        (["track", str(workdir["events"]), "--timestamps", str(workdir["timestamps"])], "--init"),
        (["track", str(workdir["events"]), "--init", "40,30,20,20"], "--every-ms"),
    ]
    for argv, needle in cases:
        rc = main(argv + ["--out", str(tmp_path / "b.txt"), "--weights", str(workdir["weights"])])
        err = capsys.readouterr().err.strip()
        assert rc == 1 and needle in err and len(err.splitlines()) == 1
    monkeypatch.setattr(pretrained, "WEIGHTS_DIR", tmp_path / "nothing")
    rc = main(["track", str(workdir["sequence"].path), "--out", str(tmp_path / "b.txt")])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and "no shipped weights" in err and len(err.splitlines()) == 1


def test_render_sequence_with_boxes(workdir, tmp_path, capsys):
    boxes = tmp_path / "boxes.txt"
    np.savetxt(boxes, workdir["boxes"] + 1.0, delimiter=",")
    out = tmp_path / "render.mp4"
    assert main(["render", str(workdir["sequence"].path), "--boxes", str(boxes), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "video:" in printed
    video = out if out.exists() else out.with_suffix(".gif")
    assert video.stat().st_size > 0
    wrong = tmp_path / "short.txt"
    np.savetxt(wrong, workdir["boxes"][:2], delimiter=",")
    assert main(["render", str(workdir["sequence"].path), "--boxes", str(wrong), "--out", str(out)]) == 1
    assert "rows" in capsys.readouterr().err


def test_render_frames_show_polarity_and_boxes(workdir):
    from siamevent.tracking.render import BACKGROUND_BGR, PREDICTION_BGR, render_frames

    stream = workdir["sequence"].events()
    frames = list(render_frames(stream, workdir["ts"], boxes=workdir["boxes"], scale=1))
    assert len(frames) == len(workdir["ts"]) and frames[0].shape == (stream.height, stream.width, 3)
    last = frames[-1]
    x, y, w, h = workdir["boxes"][-1].astype(int)
    assert tuple(last[y + h // 2, x + w]) == PREDICTION_BGR  # the right edge of the box
    assert tuple(last[5, 5]) == BACKGROUND_BGR
    assert np.count_nonzero(np.any(last != BACKGROUND_BGR, axis=2)) > 4 * w


def test_export_onnx(workdir, tmp_path, capsys):
    out = tmp_path / "onnx"
    assert main(["export-onnx", "--weights", str(workdir["weights"]), "--out", str(out)]) == 0
    assert (out / "template.onnx").stat().st_size > 0 and (out / "search.onnx").stat().st_size > 0
    assert "search.onnx" in capsys.readouterr().out


def test_demo_writes_video_boxes_and_score(workdir, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "DEMO_DURATION_US", 200_000)
    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--weights", str(workdir["weights"])]) == 0
    printed = capsys.readouterr().out
    assert "success score" in printed
    demo_dir = tmp_path / "siamevent-demo"
    assert (demo_dir / "boxes.txt").is_file()
    assert (demo_dir / "demo.mp4").is_file() or (demo_dir / "demo.gif").is_file()
    gt = Sequence(demo_dir / "sequence").groundtruth
    assert len(read_boxes(demo_dir / "boxes.txt")) == len(gt)


def test_demo_into_a_file_fails_before_generating_anything(tmp_path, capsys, monkeypatch):
    import siamevent.pipelines as pipelines

    blocker = tmp_path / "taken"
    blocker.write_text("a user's file\n")
    monkeypatch.setattr(pipelines.SiamEventTracker, "from_pretrained",
                        lambda *a, **k: pytest.fail("the demo started before checking --out"))
    assert main(["demo", "--out", str(blocker)]) == 1
    err = capsys.readouterr().err.strip()
    assert err == f"siamevent demo: error: --out {blocker}: {blocker} exists and is not a directory; choose another path"
    assert blocker.read_text() == "a user's file\n"
