"""Benchmarks read in place: each layout built here as the benchmark ships it, read by
``siamevent evaluate --format ...`` and scored.

Event files are written by dv-processing's AEDAT 4 writer (the DV software's own format, as
the DAVIS346 benchmarks ship it) and, for EventVOT, as Metavision's CSV.
"""

import json

import numpy as np
import pytest

from siamevent.cli import main

dv = pytest.importorskip("dv_processing")
cv2 = pytest.importorskip("cv2")
pytest.importorskip("aedat")

DAVIS = (346, 260)
#: the recording clock of a real DAVIS file: UNIX microseconds
T0 = 1_600_000_000_000_000
FRAME_US = 20_000
NUM_ROWS = 12
SIDE = 24


def square_box(k: int) -> np.ndarray:
    """The target at frame k: a bright square moving right 3 px a frame, 0-based x, y, w, h."""
    return np.array([60.0 + 3 * k, 90.0, SIDE, SIDE])


def square_image(k: int, size=DAVIS) -> np.ndarray:
    image = np.zeros((size[1], size[0]), np.uint8)
    x, y, w, h = square_box(k).astype(int)
    image[y:y + h, x:x + w] = 255
    return image


def square_events(num_frames: int, first_us: int) -> list[tuple[int, int, int, bool]]:
    """(t, x, y, on) events of the bands the square's leading (on) and trailing (off) edges sweep
    each frame interval, each pixel once: what a DAVIS sees of it, about 1,500 events in all."""
    events = []
    step = int(square_box(1)[0] - square_box(0)[0])
    for k in range(1, num_frames):
        x, y, _, _ = square_box(k)
        t_start = first_us + (k - 1) * FRAME_US
        for i in range(SIDE):
            for j in range(step):
                t = t_start + 1 + ((i * step + j) * FRAME_US) // (SIDE * step)
                events.append((t, int(x + SIDE - step + j), int(y + i), True))
                events.append((t, int(x - step + j), int(y + i), False))
    return events


def write_aedat4(path, num_frames: int, *, first_us: int = T0) -> list[int]:
    """A DAVIS346 AEDAT 4 file: events, and APS frame k at ``first_us + k * FRAME_US``."""
    import datetime

    writer = dv.io.MonoCameraWriter(str(path), dv.io.MonoCameraWriter.DAVISConfig("DAVIS346_test", DAVIS))
    store = dv.EventStore()
    for t, x, y, on in square_events(num_frames, first_us):
        store.push_back(t, x, y, on)
    writer.writeEvents(store)
    times = []
    for k in range(num_frames):
        frame = dv.Frame(first_us + k * FRAME_US, square_image(k))
        frame.exposure = datetime.timedelta(microseconds=2_000)
        writer.writeFrame(frame)
        times.append(first_us + k * FRAME_US)
    del writer  # closes the file
    return times


def write_images(folder, names, first_frame: int = 0, size=DAVIS):
    folder.mkdir(parents=True, exist_ok=True)
    for k, name in enumerate(names):
        cv2.imwrite(str(folder / name), cv2.cvtColor(square_image(first_frame + k, size), cv2.COLOR_GRAY2BGR))


def write_boxes(path, boxes, *, sep=",", origin=0):
    lines = []
    for box in boxes:
        lines.append(sep.join("nan" if not np.isfinite(v) else f"{v + (origin if i < 2 else 0):g}"
                              for i, v in enumerate(box)))
    path.write_text("\n".join(lines) + "\n")


def gt_rows(first_frame: int = 0, num_rows: int = NUM_ROWS) -> np.ndarray:
    return np.array([square_box(first_frame + k) for k in range(num_rows)])


# ---------------------------------------------------------------------- layouts
def make_fe108(root, *, first_frame=3):
    """FE108: ROOT/{train,test}/<seq>/{events.aedat4, img/, groundtruth_rect.txt}, lists, pair.txt."""
    seq = root / "test" / "airplane"
    seq.mkdir(parents=True)
    (root / "train").mkdir()
    write_aedat4(seq / "events.aedat4", first_frame + NUM_ROWS)
    write_images(seq / "img", [f"{k + 1:04d}.jpg" for k in range(NUM_ROWS)], first_frame)
    write_boxes(seq / "groundtruth_rect.txt", gt_rows(first_frame))
    (root / "test.txt").write_text("airplane\n")
    (root / "train.txt").write_text("")
    (root / "pair.txt").write_text(f"airplane {first_frame}\n")
    return root


def make_fe240hz(root, rows_per_frame=3):
    seq = root / "test" / "dove"
    seq.mkdir(parents=True)
    write_aedat4(seq / "events.aedat4", NUM_ROWS)
    write_images(seq / "img", [f"{k + 1:04d}.jpg" for k in range(NUM_ROWS)])
    rows = [square_box(k) + [3 * r / rows_per_frame, 0, 0, 0] for k in range(NUM_ROWS) for r in range(rows_per_frame)]
    write_boxes(seq / "groundtruth_rect.txt", rows)
    return root


def make_aps_layout(root, name, frames_dir, absent_file, absent_rows, *, zero_absent=False):
    """VisEvent / COESOT: <split>/<seq>/{<seq>.aedat4, frames, event images, groundtruth.txt, present flags}."""
    seq = root / "test" / name
    seq.mkdir(parents=True)
    write_aedat4(seq / f"{name}.aedat4", NUM_ROWS)
    write_images(seq / frames_dir, [f"frame{k:04d}.bmp" for k in range(NUM_ROWS)])
    gt = gt_rows()
    if zero_absent:
        gt[list(absent_rows)] = 0.0  # VisEvent writes 0,0,0,0 where the target is absent
    write_boxes(seq / "groundtruth.txt", gt)
    (seq / absent_file).write_text("".join("0\n" if k in absent_rows else "1\n" for k in range(NUM_ROWS)))
    (root / "test" / "list.txt").write_text(name + "\n")
    return seq


def make_visevent(root, *, absent_rows=(5,)):
    name = "dvSave-2021_02_06_08_56_40_windowPattern2"
    seq = make_aps_layout(root, name, "vis_imgs", "absent_label.txt", absent_rows, zero_absent=True)
    (seq / "event_imgs").mkdir()
    return root


def make_coesot(root, *, absent_rows=(4,)):
    name = "dvSave-2022_03_21_09_05_49"
    seq = make_aps_layout(root, name, f"{name}_aps", "absent.txt", absent_rows)
    (seq / f"{name}_dvs").mkdir()
    return root


def make_eventvot(root, *, size=(320, 240)):
    """EventVOT: <split>/<seq>/{<seq>.csv (x,y,p,t us), img/, groundtruth.txt, absent.txt}."""
    name = "recording_2022-10-10_17-28-24"
    seq = root / "test" / name
    seq.mkdir(parents=True)
    events = square_events(NUM_ROWS + 1, 5_000_000)
    (seq / f"{name}.csv").write_text("".join(f"{x},{y},{int(on)},{t}\n" for t, x, y, on in events))
    write_images(seq / "img", [f"{k + 1:04d}.bmp" for k in range(NUM_ROWS)], 1, size)
    write_boxes(seq / "groundtruth.txt", gt_rows(1))
    (seq / "absent.txt").write_text("1\n" * NUM_ROWS)
    return root


def make_otb(root):
    seq = root / "Crossing"
    write_images(seq / "img", [f"{k + 1:04d}.jpg" for k in range(NUM_ROWS)])
    write_boxes(seq / "groundtruth_rect.txt", gt_rows(), sep="\t", origin=1)
    return root


def make_vot(root):
    """VOT: list.txt, <seq>/color/*.jpg, groundtruth.txt of 8-value polygons (1-based)."""
    seq = root / "ball1"
    write_images(seq / "color", [f"{k + 1:08d}.jpg" for k in range(NUM_ROWS)])
    lines = []
    for x, y, w, h in gt_rows():
        x, y = x + 1, y + 1
        lines.append(",".join(f"{v:g}" for v in (x, y, x + w, y, x + w, y + h, x, y + h)))
    (seq / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    (root / "list.txt").write_text("ball1\n")
    return root


def make_got10k(root, *, absent_rows=(6,)):
    seq = root / "val" / "GOT-10k_Val_000001"
    write_images(seq, [f"{k + 1:08d}.jpg" for k in range(NUM_ROWS)])
    write_boxes(seq / "groundtruth.txt", gt_rows())
    (seq / "absence.label").write_text("".join("1\n" if k in absent_rows else "0\n" for k in range(NUM_ROWS)))
    (seq / "meta_info.ini").write_text("[METAINFO]\nanno_fps: 10Hz\n")
    (root / "val" / "list.txt").write_text("GOT-10k_Val_000001\n")
    return root


LAYOUTS = {
    "fe108": (make_fe108, "test", ["csrt", "csrt-frames"]),
    "fe240hz": (make_fe240hz, "test", ["csrt", "csrt-frames"]),
    "visevent": (make_visevent, "test", ["csrt", "csrt-frames"]),
    "coesot": (make_coesot, "test", ["csrt", "csrt-frames"]),
    "eventvot": (make_eventvot, "test", ["csrt"]),
    "otb": (make_otb, None, ["csrt-frames"]),
    "vot": (make_vot, None, ["csrt-frames"]),
    "got10k": (make_got10k, "val", ["csrt-frames"]),
}


@pytest.mark.parametrize("format", list(LAYOUTS))
def test_evaluate_reads_each_benchmark_layout_and_scores_it(format, tmp_path, capsys):
    make, split, trackers = LAYOUTS[format]
    root = make(tmp_path / format)
    out = tmp_path / "out"
    argv = ["evaluate", "--dataset", str(root), "--format", format, "--trackers", ",".join(trackers),
            "--out", str(out), "--workers", "1"]
    if split:
        argv += ["--split", split]
    assert main(argv) == 0, capsys.readouterr().err
    results = json.loads((out / "results.json").read_text())
    assert set(results["trackers"]) == set(trackers), results["failures"]
    (name,) = results["sequences"]
    for tracker in trackers:
        overall = results["trackers"][tracker]["overall"]
        # a bright square on black, read from the benchmark's own frames: easy to follow; CSRT on
        # event frames is rougher (0.39 on FE240hz's rows between frames; 0.21 with the events left on
        # the file's clock); the row times themselves are checked exactly below
        assert overall["success_score"] > (0.8 if tracker.endswith("-frames") else 0.35), (tracker, overall)
        rows = (out / tracker / f"{name}.txt").read_text().splitlines()
        assert len(rows) == len(results_gt(root, format, split))
    assert results["settings"]["dataset_layout"]["format"] == format


def results_gt(root, format, split):
    from siamevent.data.benchmarks import open_benchmark

    (sequence,) = open_benchmark(root, format, split=split)
    return sequence.groundtruth


@pytest.mark.parametrize("format", list(LAYOUTS))
def test_each_layout_is_detected(format, tmp_path):
    from siamevent.data.benchmarks import detect_format

    make, _, _ = LAYOUTS[format]
    assert detect_format(make(tmp_path / format)) == format


def test_fe108_rows_are_the_aps_frames_from_the_start_frame_on(tmp_path):
    from siamevent.data.benchmarks import open_benchmark

    (seq,) = open_benchmark(make_fe108(tmp_path / "fe108", first_frame=3), split="test")
    assert seq.time_origin_us == T0 + 3 * FRAME_US
    assert np.array_equal(seq.timestamps_us, np.arange(NUM_ROWS) * FRAME_US)
    assert seq.sensor_size == DAVIS
    np.testing.assert_array_equal(seq.groundtruth, gt_rows(3))
    # events come on the sequence's clock, from the file read in windows
    window = seq.events().slice_time_right_closed(0, FRAME_US)
    assert len(window) == 2 * 3 * SIDE and window.t.min() > 0 and window.t.max() <= FRAME_US


def test_fe240hz_rows_are_spaced_evenly_between_aps_frames(tmp_path):
    from siamevent.data.benchmarks import open_benchmark

    (seq,) = open_benchmark(make_fe240hz(tmp_path / "fe240"), "fe240hz", split="test")
    assert len(seq.groundtruth) == 3 * NUM_ROWS
    assert list(seq.timestamps_us[:4]) == [0, round(FRAME_US / 3), round(2 * FRAME_US / 3), FRAME_US]
    assert seq.frame_paths()[:4] == [seq.frame_paths()[0]] * 3 + [seq.frame_paths()[3]]


def test_absent_labels_become_nan_rows(tmp_path):
    from siamevent.data.benchmarks import open_benchmark

    for make, split, absent in ((make_visevent, "test", 5), (make_coesot, "test", 4), (make_got10k, "val", 6)):
        (seq,) = open_benchmark(make(tmp_path / make.__name__), split=split)
        nan_rows = np.flatnonzero(np.isnan(seq.groundtruth).any(axis=1))
        assert list(nan_rows) == [absent], make.__name__


def test_frame_folders_without_events_say_how_to_get_them(tmp_path, capsys):
    """Raw OTB: the event tracker fails with one line naming `siamevent simulate`; frames still score."""
    root = make_otb(tmp_path / "otb")
    out = tmp_path / "out"
    rc = main(["evaluate", "--dataset", str(root), "--trackers", "csrt,csrt-frames", "--out", str(out),
               "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 0
    failure = [line for line in err.splitlines() if "csrt failed" in line]
    assert len(failure) == 1 and "siamevent simulate" in failure[0] and "no events" in failure[0]
    assert "Traceback" not in err
    results = json.loads((out / "results.json").read_text())
    assert set(results["trackers"]) == {"csrt-frames"}


def test_otb_boxes_are_shifted_to_0_based_and_event_benchmarks_kept(tmp_path):
    from siamevent.data.benchmarks import open_benchmark

    (otb,) = open_benchmark(make_otb(tmp_path / "otb"))
    np.testing.assert_array_equal(otb.groundtruth, gt_rows())  # written 1-based, read 0-based
    (coesot,) = open_benchmark(make_coesot(tmp_path / "coesot", absent_rows=()), split="test")
    np.testing.assert_array_equal(coesot.groundtruth, gt_rows())


def test_vot_polygon_rule_axis_or_got10k_area(tmp_path):
    from siamevent.data.benchmarks import open_benchmark
    from siamevent.data.inputs import polygons_to_boxes

    root = make_vot(tmp_path / "vot")
    (axis,) = open_benchmark(root)
    (area,) = open_benchmark(root, polygon_rule="area")
    np.testing.assert_allclose(axis.groundtruth, gt_rows())
    # got10k's rule on an axis-aligned rectangle: same centre, 1 px wider and taller
    expected = gt_rows() + [-0.5, -0.5, 1.0, 1.0]
    np.testing.assert_allclose(area.groundtruth, expected)
    # a square turned 45 degrees: axis box has twice its area; got10k's keeps the area
    diamond = np.array([[10.0, 0, 20, 10, 10, 20, 0, 10]])
    np.testing.assert_allclose(polygons_to_boxes(diamond, "axis"), [[0, 0, 20, 20]])
    side = np.sqrt(200.0)  # the polygon's area is 200, its bounding box's 400
    np.testing.assert_allclose(polygons_to_boxes(diamond, "area"),
                               [[10 - (side + 1) / 2, 10 - (side + 1) / 2, side + 1, side + 1]])


def test_polygon_rule_on_the_cli_changes_the_scored_gt(tmp_path):
    root = make_vot(tmp_path / "vot")
    scores = {}
    for rule in ("axis", "area"):
        out = tmp_path / rule
        assert main(["evaluate", "--dataset", str(root), "--trackers", "csrt-frames", "--out", str(out),
                     "--workers", "1", "--polygon-rule", rule]) == 0
        results = json.loads((out / "results.json").read_text())
        scores[rule] = results["trackers"]["csrt-frames"]["overall"]["success_score"]
        assert results["settings"]["dataset_layout"]["polygon_rule"] == rule
    assert scores["axis"] != scores["area"]


def test_unknown_and_ambiguous_layouts_are_one_line_errors(tmp_path, capsys):
    from siamevent.data.benchmarks import BenchmarkError, detect_format

    (tmp_path / "empty" / "nothing").mkdir(parents=True)
    with pytest.raises(BenchmarkError, match="no known layout"):
        detect_format(tmp_path / "empty")
    both = tmp_path / "both"
    make_otb(both)
    make_got10k(both)
    (both / "GOT-10k_Val_000001").mkdir()
    for item in (both / "val" / "GOT-10k_Val_000001").iterdir():
        item.rename(both / "GOT-10k_Val_000001" / item.name)
    with pytest.raises(BenchmarkError, match="ambiguous layout, it fits otb, got10k"):
        detect_format(both)
    rc = main(["evaluate", "--dataset", str(both), "--trackers", "csrt-frames", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0 and len(err) == 1 and "--format otb or --format got10k" in err[0]


def test_split_folders_need_a_split_and_lists_must_match(tmp_path):
    from siamevent.data.benchmarks import BenchmarkError, open_benchmark

    root = make_coesot(tmp_path / "coesot")
    with pytest.raises(BenchmarkError, match="pass --split test"):
        open_benchmark(root, "coesot")
    (root / "test" / "list.txt").write_text("missing_sequence\n")
    with pytest.raises(BenchmarkError, match="missing_sequence"):
        open_benchmark(root, "coesot", split="test")
    # one split's folder given directly
    (root / "test" / "list.txt").unlink()
    assert len(open_benchmark(root / "test", "coesot")) == 1


def test_got10k_test_split_without_gt_is_refused(tmp_path):
    from siamevent.data.benchmarks import BenchmarkError, open_benchmark

    root = make_got10k(tmp_path / "got")
    (root / "val").rename(root / "test")
    seq = root / "test" / "GOT-10k_Val_000001"
    (seq / "groundtruth.txt").write_text((seq / "groundtruth.txt").read_text().splitlines()[0] + "\n")
    with pytest.raises(BenchmarkError, match="withholds the test split"):
        open_benchmark(root, "got10k", split="test")


def test_project_datasets_keep_their_default(tmp_path):
    """A directory of sequence directories is still read as before, with no --format."""
    from siamevent.data.sequence import Dataset
    from siamevent.evaluation.experiment import open_dataset
    from test_evaluate_cli import make_dataset

    dataset = open_dataset(make_dataset(tmp_path / "data"))
    assert isinstance(dataset, Dataset) and dataset.names == ["alpha", "beta"]


def test_cli_format_names_match_the_library():
    from siamevent.cli.evaluate import BENCHMARK_FORMATS, POLYGON_RULES
    from siamevent.data.benchmarks import FORMATS
    from siamevent.data.inputs import POLYGON_RULES as LIBRARY_RULES

    assert BENCHMARK_FORMATS == FORMATS and POLYGON_RULES == LIBRARY_RULES


def test_events_before_the_first_row_are_skipped_not_buffered(tmp_path):
    """A window minutes into a recording: the events before ``start_us`` are read past, not kept,
    and a window reaching earlier holds the events from ``start_us`` on."""
    from siamevent.events.streamed import open_event_source

    path = tmp_path / "long.aedat4"
    write_aedat4(path, NUM_ROWS)
    start = T0 + 5 * FRAME_US
    source = open_event_source(path, start_us=start)
    assert source._buffer["t"].min() >= start  # nothing earlier was kept
    window = source.slice_time_right_closed(start + FRAME_US, start + 2 * FRAME_US)
    assert len(window) == 2 * 3 * SIDE
    everything_before = open_event_source(path, start_us=start).slice_time_right_closed(-(2**62), start + FRAME_US)
    assert len(everything_before) == 2 * 3 * SIDE and everything_before.t.min() >= start


def test_a_run_from_a_late_row_reads_events_from_just_before_it(tmp_path, monkeypatch):
    """TRE starts runs at later GT rows: the reader opens 2 s before the first window's end,
    so a run an hour into a file does not buffer the hour before it."""
    from siamevent.data.benchmarks import base, open_benchmark

    (seq,) = open_benchmark(make_fe108(tmp_path / "fe108", first_frame=3), split="test")
    monkeypatch.setattr(base, "PREROLL_US", FRAME_US)  # the fixture is shorter than 2 s
    events = seq.events()
    t_row8 = int(seq.timestamps_us[8])
    window = events.slice_time_right_closed(t_row8 - FRAME_US, t_row8)
    assert len(window) == 2 * 3 * SIDE
    assert events._source._buffer["t"].min() >= seq.time_origin_us + t_row8 - FRAME_US


def test_an_aedat4_file_without_aps_frames_is_named(tmp_path):
    from siamevent.errors import EventFormatError
    from siamevent.events.formats.aedat4 import read_aedat4_frame_times

    path = tmp_path / "events_only.aedat4"
    writer = dv.io.MonoCameraWriter(str(path), dv.io.MonoCameraWriter.EventOnlyConfig("DVXplorer_test", DAVIS))
    store = dv.EventStore()
    store.push_back(T0, 1, 1, True)
    writer.writeEvents(store)
    del writer
    with pytest.raises(EventFormatError, match="no frame stream"):
        read_aedat4_frame_times(path)


@pytest.mark.parametrize("format", ["fe108", "eventvot"])
def test_read_in_place_gives_the_boxes_of_the_same_data_as_a_sequence_directory(format, tmp_path):
    """The benchmark read in place and the same events, GT and frames written as a sequence
    directory give every tracker the same boxes: no event is lost, moved or shifted in time."""
    from siamevent.data.benchmarks import open_benchmark
    from siamevent.data.sequence import Sequence
    from siamevent.evaluation.registry import make_tracker
    from siamevent.events.container import EventStream
    from siamevent.events.io import read_events

    make, split, _ = LAYOUTS[format]
    (seq,) = open_benchmark(make(tmp_path / format), split=split)
    events = read_events(seq.events_file, width=seq.width, height=seq.height, **seq.events_read).events.copy()
    events["t"] -= seq.time_origin_us

    def copy_frames(folder):
        (folder / "frames").mkdir()
        for k, path in enumerate(seq.frame_paths() if seq.has_frames else []):
            cv2.imwrite(str(folder / "frames" / f"{k:06d}.png"), cv2.imread(str(path)))

    Sequence.create(tmp_path / "as_sequence", EventStream(events, seq.width, seq.height), seq.groundtruth,
                    seq.timestamps_us, {"source": "test"}, extra_writer=copy_frames if seq.has_frames else None)
    converted = Sequence(tmp_path / "as_sequence", stream_events=True)
    trackers = ["siamevent", "csrt"] + (["csrt-frames"] if seq.has_frames else [])
    for name in trackers:
        in_place = make_tracker(name).track_sequence(seq).boxes
        np.testing.assert_array_equal(in_place, make_tracker(name).track_sequence(converted).boxes, err_msg=name)


def test_a_folder_mixing_otb_and_vot_videos_needs_a_format_and_each_reads_its_own(tmp_path):
    """Like the folders of videos `siamevent simulate` reads: VOT sequences with img/, beside OTB ones."""
    from siamevent.data.benchmarks import BenchmarkError, detect_format, open_benchmark

    root = make_otb(tmp_path / "videos")
    make_vot(root)
    (root / "list.txt").unlink()
    (root / "ball1" / "color").rename(root / "ball1" / "img")
    with pytest.raises(BenchmarkError, match="it fits otb, vot"):
        detect_format(root)
    assert open_benchmark(root, "otb").names == ["Crossing"]
    assert open_benchmark(root, "vot").names == ["ball1"]
