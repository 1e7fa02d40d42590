"""Outputs, memory and small CLI defects: locked train runs, timestamps outside the recording,
bounded windows on large files, the streamed .npz writer, evaluate's float options, --weights
folders and ONNX exports, truncated EVT 2.0 files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from siamevent.cli import main
from siamevent.io_utils import exclusive_lock

from test_hardening import one_error_line, small_stream


# ------------------------------------------------ train locks its --out
def test_train_into_a_locked_out_fails_at_once_naming_the_holder(tmp_path, capsys):
    from siamevent.training.trainer import LOCK_FILE

    out = tmp_path / "run"
    with exclusive_lock(out / LOCK_FILE, "--out elsewhere"):
        code = main(["train", "--config", "fast", "--out", str(out), "--epochs", "1", "--epoch-size", "2",
                     "--no-progress"])
    assert code == 1
    line = one_error_line(capsys, "train")
    assert "another siamevent run" in line and f"pid {os.getpid()}" in line
    assert not (out / "train_log.jsonl").exists()


def test_train_recovers_the_lock_of_a_killed_run_and_its_temporaries(tmp_path):
    from siamevent.errors import CheckpointError
    from siamevent.training.config import load_experiment_config
    from siamevent.training.trainer import LOCK_FILE, train

    out = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from siamevent.io_utils import exclusive_lock\n"
         f"with exclusive_lock({str(out / LOCK_FILE)!r}, 'x'):\n    print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        stale = out / ".last.pt.abcd1234.tmp.pt"
        stale.write_bytes(b"half a checkpoint")
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait(10)
    finally:
        holder.kill()
        holder.stdout.close()
    assert (out / LOCK_FILE).exists()  # kill -9 leaves the file; its lock died with the process
    # past the lock: the run fails only on what --resume needs
    with pytest.raises(CheckpointError, match="last.pt"):
        train(load_experiment_config("fast"), out, resume=True, progress=False)
    assert not stale.exists()
    assert not (out / LOCK_FILE).exists()


# ------------------------------------------------ evaluate's streaming speed factor
@pytest.mark.parametrize("factor", ["-1", "0", "nan", "inf", "-inf"])
def test_evaluate_refuses_a_speed_factor_that_is_not_positive_and_finite(tmp_path, capsys, factor):
    code = main(["evaluate", "--dataset", str(tmp_path), "--trackers", "kcf", "--out", str(tmp_path / "out"),
                 "--streaming", f"--speed-factor={factor}"])
    assert code == 1
    assert "--speed-factor) must be a positive finite number" in one_error_line(capsys, "evaluate")
    assert not (tmp_path / "out" / "results.json").exists()


def test_streaming_options_check_their_fields():
    from siamevent.errors import ConfigError
    from siamevent.evaluation.streaming import StreamingOptions

    assert StreamingOptions(speed_factor=2).speed_factor == 2
    with pytest.raises(ConfigError, match="speed factor"):
        StreamingOptions(speed_factor=float("nan"))
    with pytest.raises(ConfigError, match="min_step_us"):
        StreamingOptions(min_step_us=0)


# ------------------------------------------------ --weights folders and ONNX exports
@pytest.fixture(scope="module")
def small_net():
    import torch

    from siamevent.models import SiamEventNet
    from test_tracker import SMALL_MODEL

    torch.manual_seed(0)
    return SiamEventNet(SMALL_MODEL).eval()


def _square_inputs(tmp_path):
    from siamevent.events.io import write_events
    from test_tracker import moving_square

    stream, boxes, ts = moving_square(num_steps=8)
    write_events(stream, tmp_path / "square.h5")
    (tmp_path / "ts.txt").write_text("".join(f"{t}\n" for t in ts))
    return stream, boxes, ts


def test_track_with_backend_onnx_loads_an_export_onnx_folder(tmp_path, small_net, capsys):
    from siamevent.data.sequence import read_boxes
    from siamevent.tracking.config import tracker_preset
    from siamevent.tracking.onnx_backend import export_onnx
    from siamevent.tracking.siamevent_tracker import SiamEventTracker
    from test_tracker import SMALL_MODEL

    stream, boxes, ts = _square_inputs(tmp_path)
    export_onnx(small_net, SMALL_MODEL, tmp_path / "onnx")
    x, y, w, h = boxes[0]
    assert main(["track", str(tmp_path / "square.h5"), "--init", f"{x},{y},{w},{h}", "--timestamps",
                 str(tmp_path / "ts.txt"), "--out", str(tmp_path / "boxes.txt"), "--backend", "onnx",
                 "--weights", str(tmp_path / "onnx"), "--threads", "1"]) == 0
    expected = [row[1] for row in SiamEventTracker(small_net, SMALL_MODEL, tracker_preset("fast"))
                .track(stream, boxes[0], ts)]
    got = read_boxes(tmp_path / "boxes.txt")
    assert len(got) == len(ts)
    assert not np.allclose(expected[-1], expected[0])  # the target moved, so the network ran
    np.testing.assert_allclose(got, expected, atol=0.05)


def test_weights_that_name_a_folder_say_so(tmp_path, small_net, capsys):
    from siamevent.tracking.onnx_backend import export_onnx
    from test_tracker import SMALL_MODEL

    _, boxes, _ = _square_inputs(tmp_path)
    export_onnx(small_net, SMALL_MODEL, tmp_path / "onnx")
    (tmp_path / "run").mkdir()
    common = ["track", str(tmp_path / "square.h5"), "--init", "40,30,20,20", "--every-ms", "20",
              "--out", str(tmp_path / "boxes.txt"), "--threads", "1"]
    assert main([*common, "--weights", str(tmp_path / "run")]) == 1
    line = one_error_line(capsys, "track")
    assert "is a folder, not a checkpoint file" in line and "not found" not in line
    assert main([*common, "--weights", str(tmp_path / "onnx")]) == 1
    line = one_error_line(capsys, "track")
    assert "export-onnx" in line and "--backend onnx" in line
    assert main([*common, "--weights", str(tmp_path / "run"), "--backend", "onnx"]) == 1
    assert "model_config.json: missing" in one_error_line(capsys, "track")


def test_an_onnx_export_of_a_learned_embedding_is_refused(tmp_path):
    from siamevent.errors import CheckpointError
    from siamevent.models import SiamEventNet
    from siamevent.models.config import ModelConfig
    from siamevent.tracking.onnx_backend import export_onnx, load_export

    config = ModelConfig(representation="est", exemplar_size=87, instance_size=127, width_mult=0.25)
    export_onnx(SiamEventNet(config).eval(), config, tmp_path / "onnx")
    with pytest.raises(CheckpointError, match="'est' embedding has learned weights"):
        load_export(tmp_path / "onnx")


# ------------------------------------------------ truncated EVT 2.0
@pytest.mark.parametrize("cut", [1, 2, 3])
def test_an_evt2_file_cut_inside_a_word_warns_on_every_path(shared_data, tmp_path, capsys, cut):
    from siamevent.events.formats.common import TruncatedFileWarning
    from siamevent.events.io import iter_event_chunks, read_events

    data = (shared_data / "events" / "evt2" / "expelliarmus_evt2_sample.raw").read_bytes()
    path = tmp_path / "cut.raw"
    path.write_bytes(data[: len(data) // 2 - cut])  # half the file is on a word boundary
    with pytest.warns(TruncatedFileWarning, match=f"cut.raw: {4 - cut} trailing bytes"):
        whole = read_events(path)
    with pytest.warns(TruncatedFileWarning, match="cut.raw"):
        assert sum(len(chunk) for chunk in iter_event_chunks(path, 100_000)) == len(whole)
    assert main(["info", str(path)]) == 0
    assert "trailing bytes do not form a full 4-byte word" in capsys.readouterr().err


# ------------------------------------------------ --timestamps outside the recording
def _far_recording(tmp_path, suffix=".h5"):
    """Events whose clock starts at 1.6e15 us (a Unix-epoch camera clock), one second long."""
    from siamevent.events.container import EventStream
    from siamevent.events.io import write_events

    rng = np.random.default_rng(0)
    n = 3000
    t = 1_600_000_000_000_000 + np.sort(rng.integers(0, 1_000_000, n))
    path = tmp_path / f"far{suffix}"
    write_events(EventStream.from_arrays(rng.integers(0, 64, n), rng.integers(0, 48, n), t,
                                         rng.integers(0, 2, n), 64, 48), path)
    return path, int(t[0]), int(t[-1])


@pytest.mark.parametrize("suffix", [".h5", ".txt"])
@pytest.mark.parametrize("where", ["from zero", "1000 s before", "1000 s after"])
def test_timestamps_that_all_miss_the_recording_are_refused(tmp_path, capsys, suffix, where):
    path, first, last = _far_recording(tmp_path, suffix)
    rows = {"from zero": [-5, 10_000, 20_000],
            "1000 s before": [first - 10**9 + k * 10_000 for k in range(3)],
            "1000 s after": [last + 10**9 + k * 10_000 for k in range(3)]}[where]
    (tmp_path / "ts.txt").write_text("".join(f"{t}\n" for t in rows))
    assert main(["track", str(path), "--init", "10,10,20,20", "--timestamps", str(tmp_path / "ts.txt"),
                 "--out", str(tmp_path / "b.txt"), "--threads", "1"]) == 1
    line = one_error_line(capsys, "track")
    assert "all lie outside the recording" in line and f"spans {first} to {last} us" in line
    assert not (tmp_path / "b.txt").exists()


def test_timestamps_partly_outside_the_recording_warn_and_track(tmp_path):
    path, first, last = _far_recording(tmp_path)
    rows = [first + 100, first + 400_000, last + 1, last + 10**9, last + 2 * 10**9]
    (tmp_path / "ts.txt").write_text("".join(f"{t}\n" for t in rows))
    from siamevent.data.sequence import TimestampsOutsideWarning

    # last + 1 still sees the events after first + 400 ms; the two after it see none
    with pytest.warns(TimestampsOutsideWarning, match="2 of them lie outside the recording"):
        assert main(["track", str(path), "--init", "10,10,20,20", "--timestamps", str(tmp_path / "ts.txt"),
                     "--out", str(tmp_path / "b.txt"), "--threads", "1"]) == 0
    assert len((tmp_path / "b.txt").read_text().splitlines()) == len(rows)


# ------------------------------------------------ convert to .npz in bounded memory
def _uniform_events(n, seed=0):
    from siamevent.events.container import EventStream

    rng = np.random.default_rng(seed)
    return EventStream.from_arrays(rng.integers(0, 640, n), rng.integers(0, 480, n),
                                   np.sort(rng.integers(0, 10**7, n)), rng.integers(0, 2, n), 640, 480)


def test_convert_to_npz_streams_in_bounded_memory_and_writes_what_write_events_writes(tmp_path):
    import tracemalloc
    import zipfile

    from siamevent.events.io import convert_events, write_events

    stream = _uniform_events(600_000)
    write_events(stream, tmp_path / "source.h5")
    write_events(stream, tmp_path / "whole.npz")
    convert_events(tmp_path / "source.h5", tmp_path / "warm.npz", chunk_size=20_000)  # imports, caches
    tracemalloc.start()
    try:
        convert_events(tmp_path / "source.h5", tmp_path / "streamed.npz", chunk_size=20_000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 0.4 * stream.events.nbytes, (peak, stream.events.nbytes)  # the whole-file path holds it all
    with np.load(tmp_path / "whole.npz") as whole, np.load(tmp_path / "streamed.npz") as streamed:
        assert streamed.files == whole.files
        for name in whole.files:
            assert streamed[name].dtype == whole[name].dtype
            np.testing.assert_array_equal(streamed[name], whole[name])
    with zipfile.ZipFile(tmp_path / "whole.npz") as a, zipfile.ZipFile(tmp_path / "streamed.npz") as b:
        assert all(a.read(name) == b.read(name) for name in a.namelist())  # the same .npy bytes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["source.h5", "streamed.npz", "warm.npz", "whole.npz"]


def test_convert_to_npz_that_fails_midway_leaves_nothing(tmp_path):
    from siamevent.errors import EventValidationError
    from siamevent.events.container import TONIC_DTYPE
    from siamevent.events.io import convert_events

    stream = _uniform_events(5000)
    records = np.zeros(len(stream), TONIC_DTYPE)
    for name in ("x", "y", "t", "p"):
        records[name] = getattr(stream, name)
    records["t"][4000:] -= 10**7  # time runs backwards between two chunks
    np.save(tmp_path / "bad.npy", records)
    with pytest.raises(EventValidationError, match="decreases between chunks"):
        convert_events(tmp_path / "bad.npy", tmp_path / "out.npz", chunk_size=500)
    assert [p.name for p in tmp_path.iterdir()] == ["bad.npy"]  # no archive, no spilled columns


# ------------------------------------------------ long gaps between boxes: windows read by their tail
def _noisy_recording(n=1_200_000, duration_us=12_000_000, seed=1):
    """Uniform noise on a 640x480 sensor with a square's outline moving right through it
    (10^5 events/s: a gap of seconds holds far more events than the tracker's 300 ms reach)."""
    from siamevent.events.container import EventStream

    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, duration_us, n))
    x, y = rng.integers(0, 640, n), rng.integers(0, 480, n)
    on = rng.random(n) < 0.3
    cx = 100 + t[on] * 2e-5
    along = rng.uniform(-20, 20, on.sum())
    side = rng.integers(0, 4, on.sum())
    x[on] = np.clip(np.rint(np.where(side < 2, cx + np.where(side == 0, -20, 20), cx + along)), 0, 639)
    y[on] = np.clip(np.rint(np.where(side < 2, 240 + along, 240 + np.where(side == 2, -20, 20))), 0, 479)
    return EventStream.from_arrays(x, y, t, rng.integers(0, 2, n), 640, 480)


@pytest.fixture(scope="module")
def noisy_files(tmp_path_factory):
    from siamevent.events.container import TONIC_DTYPE
    from siamevent.events.io import write_events

    folder = tmp_path_factory.mktemp("noisy")
    stream = _noisy_recording()
    write_events(stream, folder / "noisy.h5")
    records = np.zeros(len(stream), TONIC_DTYPE)
    for name in ("x", "y", "t", "p"):
        records[name] = getattr(stream, name)
    np.save(folder / "noisy.npy", records)
    return stream, folder


@pytest.fixture(scope="module")
def fast_tracker():
    from siamevent.tracking.siamevent_tracker import SiamEventTracker

    return SiamEventTracker.from_pretrained("fast", num_threads=1)


INIT = (76.0, 216.0, 48.0, 48.0)


@pytest.mark.parametrize("suffix", [".h5", ".npy"])
@pytest.mark.parametrize("gap_us", [100_000, 1_000_000, 5_900_000])
def test_windows_read_by_their_tail_give_the_boxes_of_whole_windows(noisy_files, fast_tracker, monkeypatch,
                                                                    suffix, gap_us):
    from siamevent.events import streamed

    stream, folder = noisy_files
    monkeypatch.setattr(streamed, "TAIL_BLOCK_EVENTS", 20_000)  # many blocks per gap
    times = np.arange(20_000, min(12_000_000, 8 * gap_us), gap_us)  # a 100 ms gap reaches back 300 ms
    whole = [row[1] for row in fast_tracker.track(stream, INIT, times)]
    source = streamed.open_event_source(folder / f"noisy{suffix}", history_us=fast_tracker.config.reach_us,
                                        chunk_size=15_000) if suffix == ".npy" else \
        streamed.open_event_source(folder / f"noisy{suffix}")
    tailed = [row[1] for row in fast_tracker.track(source, INIT, times)]
    assert fast_tracker.num_skipped < fast_tracker.num_updates  # the network ran
    np.testing.assert_array_equal(np.array(tailed), np.array(whole))


@pytest.mark.parametrize("suffix", [".h5", ".npy"])
def test_boxes_far_apart_hold_a_bounded_tail_not_the_gap(noisy_files, fast_tracker, monkeypatch, suffix):
    import tracemalloc

    from siamevent.events import streamed

    _, folder = noisy_files
    monkeypatch.setattr(streamed, "TAIL_BLOCK_EVENTS", 20_000)
    times = [20_000, 6_000_000, 11_990_000]  # two gaps of about 600,000 events
    gap_bytes = 600_000 * streamed.EVENT_DTYPE.itemsize

    def peak_while_tracking() -> int:
        source = streamed.open_event_source(folder / f"noisy{suffix}", history_us=fast_tracker.config.reach_us,
                                            **({"chunk_size": 20_000} if suffix == ".npy" else {}))
        tracemalloc.start()
        try:
            rows = list(fast_tracker.track(source, INIT, times))
            return tracemalloc.get_traced_memory()[1], rows
        finally:
            tracemalloc.stop()

    peak_while_tracking()  # compiles and caches first
    peak, rows = peak_while_tracking()
    assert len(rows) == 3 and fast_tracker.num_skipped == 0
    # holding a gap takes its events' gap_bytes, and reading them validated copies of about 5x that
    assert peak < gap_bytes, (peak, gap_bytes)
