"""`siamevent track` on a person's own recording: confidence and state in the outputs, timed box
files, a start time, a still to pick a box from, --select, --device, RPG folders and the smaller
defects. A stub tracker stands in for the network where the numbers do not matter."""

from __future__ import annotations

import json

import numpy as np
import pytest

from siamevent.cli import main
from siamevent.data.sequence import read_boxes
from siamevent.errors import ConfigError, SiamEventError
from siamevent.events.io import write_events
from siamevent.tracking.base import EventTracker, TrackedBox, TrackResult
from siamevent.tracking.config import tracker_preset
from siamevent.tracking.siamevent_tracker import SiamEventTracker
from test_tracker import moving_square

#: the stub's state and confidence for its 1st, 2nd, ... update (the init box is tracked, confidence 1)
STUB_STATES = (("tracked", 0.9), ("uncertain", 0.3), ("lost", 0.05))


class StubTracker(EventTracker):
    """Moves the box 1 px right per update and cycles through STUB_STATES."""

    name = "stub"

    def __init__(self):
        self.config = tracker_preset("fast")
        self.times = []

    def init(self, events, box, t_us):
        self.box, self.k = tuple(float(v) for v in box), 0
        self.times.append(t_us)

    def update(self, events, t_us):
        state, confidence = STUB_STATES[self.k % len(STUB_STATES)]
        self.k += 1
        self.times.append(t_us)
        x, y, w, h = self.box
        self.box = (x + 1.0, y, w, h)
        return TrackedBox(self.box, confidence, state)

    def collect(self, rows, **info):
        return TrackResult.from_rows(rows, **info)


@pytest.fixture
def stub(monkeypatch):
    tracker = StubTracker()
    monkeypatch.setattr(SiamEventTracker, "from_pretrained", classmethod(lambda cls, *a, **k: tracker))
    return tracker


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    stream, boxes, ts = moving_square(num_steps=5)  # events from -19999 us to 100000 us
    path = tmp_path_factory.mktemp("usability") / "events.h5"
    write_events(stream, path)
    return {"path": path, "stream": stream, "t_first": int(stream.t_first), "t_last": int(stream.t_last)}


def track(recording, tmp_path, *extra):
    return main(["track", str(recording["path"]), "--init", "40,30,20,20", "--out", str(tmp_path / "b.txt"),
                 *extra])


# ------------------------------------------------------------------ confidence and state
def test_json_lines_rows_carry_confidence_and_state(recording, tmp_path, capsys, stub):
    assert track(recording, tmp_path, "--every-ms", "20", "--json-lines", "--json") == 0
    lines = capsys.readouterr().out.strip().splitlines()
    rows = [json.loads(line) for line in lines if line.startswith('{"t_us"')]
    assert len(rows) == 6  # every 20 ms from the first event (-19945 us) to the last (99999 us)
    assert rows[0] == {"t_us": recording["t_first"], "box": [40.0, 30.0, 20.0, 20.0], "confidence": 1.0,
                       "state": "tracked"}
    assert [r["state"] for r in rows[1:4]] == ["tracked", "uncertain", "lost"]
    assert [r["confidence"] for r in rows[1:4]] == [0.9, 0.3, 0.05]
    summary = json.loads(lines[-1])
    assert summary["states"] == {"tracked": 3, "uncertain": 2, "lost": 1}
    assert "2 uncertain, 1 lost" in lines[-2]


def test_json_lines_write_null_where_a_tracker_has_no_confidence():
    from siamevent.tracking.base import box_json_fields

    assert box_json_fields((1, 2, 3, 4)) == {"box": [1.0, 2.0, 3.0, 4.0], "confidence": None, "state": "tracked"}
    json.dumps(box_json_fields(TrackedBox((1, 2, 3, 4))), allow_nan=False)


def test_the_default_box_file_stays_x_y_w_h(recording, tmp_path, stub):
    assert track(recording, tmp_path, "--every-ms", "20") == 0
    text = (tmp_path / "b.txt").read_text().splitlines()
    assert text[0] == "40.00,30.00,20.00,20.00" and len(text) == 6
    assert read_boxes(tmp_path / "b.txt").shape == (6, 4)


def test_with_times_and_confidence_the_box_file_has_a_header_and_the_columns(recording, tmp_path, stub):
    assert track(recording, tmp_path, "--every-ms", "20", "--with-times", "--with-confidence") == 0
    lines = (tmp_path / "b.txt").read_text().splitlines()
    assert lines[0] == "# t_us,x,y,w,h,confidence"
    table = np.loadtxt(tmp_path / "b.txt", delimiter=",", comments="#")
    assert table.shape == (6, 6)
    np.testing.assert_array_equal(table[:, 0], recording["t_first"] + 20_000 * np.arange(6))
    np.testing.assert_allclose(table[:3, 5], [1.0, 0.9, 0.3])
    np.testing.assert_allclose(table[1, 1:5], [41, 30, 20, 20])
    assert track(recording, tmp_path, "--every-ms", "20", "--with-times") == 0
    assert (tmp_path / "b.txt").read_text().splitlines()[:2] == [
        "# t_us,x,y,w,h", f"{recording['t_first']},40.000,30.000,20.000,20.000"]


def test_the_video_gets_the_states(recording, tmp_path, stub, monkeypatch):
    import siamevent.tracking.render as render

    drawn = []
    original = render.draw_tracked_box
    monkeypatch.setattr(render, "draw_tracked_box", lambda image, box, state, confidence, scale:
                        drawn.append((state, confidence)) or original(image, box, state, confidence, scale))
    assert track(recording, tmp_path, "--every-ms", "20", "--video", str(tmp_path / "v.mp4")) == 0
    assert [s for s, _ in drawn[:4]] == ["tracked", "tracked", "uncertain", "lost"]
    assert drawn[2][1] == pytest.approx(0.3)


# ------------------------------------------------------------------ times
def test_start_s_counts_from_the_first_event_and_end_s_too(recording, tmp_path, stub):
    assert track(recording, tmp_path, "--every-ms", "10", "--start-s", "0.05", "--end-s", "0.08") == 0
    t0 = recording["t_first"]
    assert stub.times == [t0 + 50_000, t0 + 60_000, t0 + 70_000, t0 + 80_000]


def test_start_us_is_absolute(recording, tmp_path, stub):
    assert track(recording, tmp_path, "--every-ms", "25", "--start-us", "30000", "--end-us", "90000") == 0
    assert stub.times == [30_000, 55_000, 80_000]


@pytest.mark.parametrize("extra, message", [
    (["--every-ms", "10", "--start-s", "5"], "outside the recording"),
    (["--every-ms", "10", "--start-s", "0.05", "--end-s", "0.01"], "must come after the start"),
    (["--every-ms", "10", "--start-s", "-1"], "must be a finite number of seconds >= 0"),
    (["--every-ms", "10", "--start-s", "nan"], "must be a finite number of seconds >= 0"),
    (["--start-s", "0.05"], "pass --every-ms"),
])
def test_a_bad_span_is_one_line(recording, tmp_path, capsys, stub, extra, message):
    assert track(recording, tmp_path, *extra) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert not (tmp_path / "b.txt").exists()


# ------------------------------------------------------------------ a box a person can pick
def test_render_at_s_writes_a_still_in_sensor_coordinates(recording, tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "frame.png"
    assert main(["render", str(recording["path"]), "--at-s", "0.05", "--zoom", "3", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "zoom 3x" in printed and f"t = {recording['t_first'] + 50_000} us" in printed
    with Image.open(out) as image:
        width, height = image.size
    # 128x96 sensor pixels at 3 image pixels each, plus the margins of the axis labels
    assert 128 * 3 < width < 128 * 3 + 100 and 96 * 3 < height < 96 * 3 + 120


def test_render_at_us_and_the_still_checks(recording, tmp_path, capsys):
    assert main(["render", str(recording["path"]), "--at-us", "60000", "--out", str(tmp_path / "f.png")]) == 0
    assert "zoom 4x" in capsys.readouterr().out  # the video's scale for a 128-pixel sensor
    assert main(["render", str(recording["path"]), "--at-s", "0.05", "--out", str(tmp_path / "f.mp4")]) == 1
    assert "a still is written as" in capsys.readouterr().err
    assert main(["render", str(recording["path"]), "--at-s", "-2", "--out", str(tmp_path / "g.png")]) == 1
    assert ">= 0" in capsys.readouterr().err
    assert main(["render", str(recording["path"]), "--out", str(tmp_path / "g.png")]) == 1
    assert "pass --at-s T" in capsys.readouterr().err
    assert not (tmp_path / "g.png").exists() and not (tmp_path / "f.mp4").exists()


def test_select_without_a_display_is_one_line(recording, tmp_path, capsys, stub, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["track", str(recording["path"]), "--select", "--every-ms", "20",
                 "--out", str(tmp_path / "b.txt")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no display" in err and "--at-s" in err


def test_select_with_headless_opencv_says_what_to_install(recording, tmp_path, capsys, stub, monkeypatch):
    import cv2

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(cv2, "getBuildInformation", lambda: "  GUI:    NONE\n")
    monkeypatch.setattr(cv2, "selectROI", lambda *a, **k: pytest.fail("a window was opened"))
    assert main(["track", str(recording["path"]), "--select", "--every-ms", "20",
                 "--out", str(tmp_path / "b.txt")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install opencv-contrib-python" in err


def test_select_hands_the_drawn_box_to_the_tracker_in_sensor_pixels(recording, tmp_path, stub, monkeypatch):
    import cv2

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(cv2, "getBuildInformation", lambda: "GUI: GTK3")
    shown = []
    monkeypatch.setattr(cv2, "selectROI", lambda title, image, **k: shown.append(image.shape) or (160, 120, 80, 80))
    monkeypatch.setattr(cv2, "destroyWindow", lambda title: None)
    assert main(["track", str(recording["path"]), "--select", "--every-ms", "20",
                 "--out", str(tmp_path / "b.txt")]) == 0
    assert shown == [(96 * 4, 128 * 4, 3)]
    assert (tmp_path / "b.txt").read_text().splitlines()[0] == "40.00,30.00,20.00,20.00"


# ------------------------------------------------------------------ --device
def test_device_selection(monkeypatch):
    import torch

    from siamevent.devices import choose_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert choose_device("auto").type == "cpu" and choose_device("cpu").type == "cpu"
    with pytest.raises(ConfigError, match="--device cuda asks for a GPU"):
        choose_device("cuda")
    with pytest.raises(ConfigError, match="must be one of"):
        choose_device("tpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert choose_device("auto") == torch.device("cuda", 0)
    assert choose_device("cuda", index=3) == torch.device("cuda", 1)
    assert choose_device("cpu").type == "cpu"


@pytest.mark.parametrize("command", [
    ["track", "{events}", "--init", "40,30,20,20", "--every-ms", "20", "--out", "{tmp}/b.txt", "--device", "cuda"],
    ["evaluate", "--dataset", "{tmp}", "--trackers", "siamevent", "--out", "{tmp}/ev", "--device", "cuda"],
    ["train", "--config", "fast", "--out", "{tmp}/run", "--device", "cuda"],
    ["train", "--config", "fast", "--out", "{tmp}/run", "--device", "cpu", "--amp"],
])
def test_cuda_asked_for_and_absent_is_one_line(recording, tmp_path, capsys, monkeypatch, command):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    argv = [a.format(events=recording["path"], tmp=tmp_path) for a in command]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ("asks for a GPU" in err or "--amp" in err)
    assert not (tmp_path / "run").exists() and not (tmp_path / "ev").exists()


def test_track_passes_the_device_to_the_tracker(recording, tmp_path, capsys, monkeypatch):
    import torch

    asked = []
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    monkeypatch.setattr(SiamEventTracker, "from_pretrained",
                        classmethod(lambda cls, config, weights, device, **k: asked.append(device) or StubTracker()))
    for device in ("auto", "cuda", "cpu"):
        assert track(recording, tmp_path, "--every-ms", "20", "--device", device) == 0
    assert asked == ["auto", "cuda", "cpu"]
    assert track(recording, tmp_path, "--every-ms", "20", "--device", "cuda", "--backend", "onnx") == 1
    assert "--backend onnx runs on the CPU" in capsys.readouterr().err


def test_the_tracker_network_goes_to_the_chosen_device(tmp_path):
    import torch

    from siamevent.models import SiamEventNet
    from siamevent.training.checkpoint import save_checkpoint
    from siamevent.training.config import ExperimentConfig
    from test_tracker import SMALL_MODEL

    weights = save_checkpoint(tmp_path / "m.pt", SiamEventNet(SMALL_MODEL), ExperimentConfig(name="t", model=SMALL_MODEL))
    tracker = SiamEventTracker.from_pretrained("fast", weights, device="cpu")
    assert tracker.locator.branches.device == torch.device("cpu")
    with pytest.raises(SiamEventError):
        SiamEventTracker.from_pretrained("fast", weights, device="gpu")


# ------------------------------------------------------------------ smaller defects
def test_simulate_fps_help_says_meta_json_wins_as_it_does(capsys):
    assert main(["simulate", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "overrides meta.json" not in text
    assert "timestamps.txt and meta.json win" in text


def test_simulate_fps_behaviour_matches_the_help(tmp_path):
    import cv2

    from siamevent.data.inputs import load_video_input

    for k in range(3):
        cv2.imwrite(str(tmp_path / f"{k:03d}.png"), np.full((8, 8, 3), 40 * k, np.uint8))
    assert load_video_input(tmp_path, fps=10).fps == 10  # nothing in the folder says the rate
    (tmp_path / "meta.json").write_text('{"fps": 25}')
    with pytest.warns(UserWarning, match="--fps 10 is ignored"):
        assert load_video_input(tmp_path, fps=10).fps == 25


@pytest.fixture
def rpg_folder(tmp_path):
    """A small RPG-style recording: events.txt (t[s] x y p) and groundtruth/<object>.txt (t_us,x,y,w,h)."""
    stream, boxes, ts = moving_square(num_steps=5)
    folder = tmp_path / "rpg"
    (folder / "groundtruth").mkdir(parents=True)
    keep = stream.t >= 0
    rows = np.column_stack([stream.t[keep] / 1e6, stream.x[keep], stream.y[keep], stream.p[keep]])
    np.savetxt(folder / "events.txt", rows, fmt=["%.6f", "%d", "%d", "%d"])
    gt = np.column_stack([ts[1:], boxes[1:]])
    np.savetxt(folder / "groundtruth" / "square.txt", gt, fmt="%d", delimiter=",")
    np.savetxt(folder / "groundtruth" / "other.txt", gt, fmt="%d", delimiter=",")
    return folder


def test_info_summarises_an_rpg_folder(rpg_folder, capsys):
    assert main(["info", str(rpg_folder), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["format"] == "text" and info["num_events"] > 0
    assert info["rpg_objects"] == ["other", "square"]
    assert (info["width"], info["height"]) == (240, 180)


def test_track_an_rpg_folder_with_gt_name(rpg_folder, tmp_path, capsys, stub):
    assert main(["track", str(rpg_folder), "--gt-name", "square", "--out", str(tmp_path / "b.txt"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames"] == 5 and 0 <= summary["success"] <= 1
    assert stub.times == [20_000, 40_000, 60_000, 80_000, 100_000]
    assert (tmp_path / "b.txt").read_text().splitlines()[0] == "43.00,30.00,20.00,20.00"
    assert main(["track", str(rpg_folder), "--init", "40,30,20,20", "--every-ms", "50",
                 "--out", str(tmp_path / "c.txt")]) == 0


def test_track_an_rpg_folder_without_gt_name_says_what_to_pass(rpg_folder, tmp_path, capsys, stub):
    assert main(["track", str(rpg_folder), "--out", str(tmp_path / "b.txt")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--gt-name" in err and "other, square" in err
    assert main(["track", str(rpg_folder), "--gt-name", "cup", "--out", str(tmp_path / "b.txt")]) == 1
    assert "has no object 'cup'" in capsys.readouterr().err


def test_the_shared_rpg_recording_is_accepted(shared_data, capsys):
    folder = shared_data / "events" / "rpg_dynamic_translation_0.49s"
    assert main(["info", str(folder), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["num_events"] == 58_682 and info["rpg_objects"] == ["books", "cup", "drone", "head", "monitor"]


def test_the_success_score_says_what_it_is(tmp_path, capsys, stub):
    from siamevent.data.sequence import Sequence

    stream, boxes, ts = moving_square(num_steps=3)
    sequence = Sequence.create(tmp_path / "seq", stream, boxes, ts, {"source": "test"})
    assert main(["track", str(sequence.path), "--out", str(tmp_path / "b.txt")]) == 0
    line = capsys.readouterr().out
    assert "success score" in line and "OTB success AUC against the ground truth" in line and "0-1" in line


def test_live_json_lines_rows_carry_confidence_and_state(tmp_path):
    from siamevent.live.loop import run_live
    from siamevent.times import timestamps_every
    from test_live import MemorySource, RowCounter

    stream, boxes, _ = moving_square(num_steps=6)
    times = timestamps_every(stream.t_first, stream.t_last, 20)
    rows = RowCounter()
    # batch j is released only once row j - 2 is written, so the loop never falls behind
    source = MemorySource(stream, [stream.t_first - 1, *times.tolist(), stream.t_last],
                          release=lambda j: len(rows.records) >= j - 1)
    run_live(source, StubTracker(), boxes[0], 20, tmp_path / "live.txt", json_lines=rows)
    assert rows.records[0]["confidence"] == 1.0 and rows.records[0]["state"] == "tracked"
    assert [(r["state"], r["confidence"]) for r in rows.records[1:4]] == list(STUB_STATES)
    assert all({"t_us", "box", "latency_ms", "skipped"} <= set(r) for r in rows.records)


def test_render_reads_a_timed_box_file_and_its_times(recording, tmp_path, capsys, stub, monkeypatch):
    import siamevent.tracking.render as render

    assert track(recording, tmp_path, "--every-ms", "20", "--start-s", "0.02", "--with-times",
                 "--with-confidence") == 0
    seen = {}
    original = render.render_video
    monkeypatch.setattr(render, "render_video", lambda stream, ts, out, **k: seen.update(ts=ts, boxes=k["boxes"])
                        or original(stream, ts, out, **k))
    assert main(["render", str(recording["path"]), "--boxes", str(tmp_path / "b.txt"),
                 "--out", str(tmp_path / "v.mp4")]) == 0
    np.testing.assert_array_equal(seen["ts"], recording["t_first"] + 20_000 * np.arange(1, 6))
    np.testing.assert_allclose(seen["boxes"][1], [41, 30, 20, 20])


def test_box_files_round_trip(tmp_path):
    from siamevent.data.box_files import BoxColumns, read_box_file

    boxes = np.array([[1.25, 2, 3, 4], [np.nan] * 4])
    for with_times, with_confidence in ((False, False), (True, False), (False, True), (True, True)):
        path = tmp_path / f"{with_times}{with_confidence}.txt"
        BoxColumns(with_times, with_confidence).write(path, [5, 9], boxes, [1.0, np.nan])
        read, times = read_box_file(path)
        np.testing.assert_allclose(read, boxes)
        assert (times.tolist() if times is not None else None) == ([5, 9] if with_times else None)
    (tmp_path / "bad.txt").write_text("# t_us,x,y\n1,2,3\n")
    with pytest.raises(SiamEventError, match="needs x, y, w and h"):
        read_box_file(tmp_path / "bad.txt")


def test_a_sequence_started_later_needs_the_box_at_that_time(tmp_path, capsys, stub):
    from siamevent.data.sequence import Sequence

    stream, boxes, ts = moving_square(num_steps=5)
    sequence = Sequence.create(tmp_path / "seq", stream, boxes, ts, {"source": "test"})
    out = str(tmp_path / "b.txt")
    assert main(["track", str(sequence.path), "--every-ms", "20", "--start-us", "40000", "--out", out]) == 1
    assert "pass --init x,y,w,h, the box at that time" in capsys.readouterr().err
    assert main(["track", str(sequence.path), "--every-ms", "20", "--out", out]) == 0  # from the first GT row
    assert stub.times[0] == ts[0]
