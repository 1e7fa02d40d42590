"""Live tracking (siamevent.live, ``siamevent track dv://...``, ``siamevent replay``), on loopback only.

The scheduler tests feed the loop from an in-memory source and need nothing extra.
The network tests run ``siamevent replay`` and ``siamevent track dv://127.0.0.1:P``
as separate processes on free ports (bound on port 0 first) and skip only where
dv-processing is not importable. They use a small random network so an update takes
milliseconds even on a busy machine: what they check is the loop, not the tracker.
"""

from __future__ import annotations

import json
import queue
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import torch

from siamevent.cli import main
from siamevent.data.sequence import read_boxes
from siamevent.events.io import describe_events, read_events
from siamevent.live import INSTALL_HINT, LiveStreamError, require_dv
from siamevent.live.loop import UpdateClock, box_line, run_live
from siamevent.live.replay import PACKET_S
from siamevent.live.sources import EventSource, LiveInput, is_live_input, parse_live_input
from siamevent.models import SiamEventNet
from siamevent.times import timestamps_every
from siamevent.training.checkpoint import save_checkpoint
from siamevent.training.config import ExperimentConfig
from processes import wait_until_ended
from test_tracker import SMALL_MODEL, make_tracker, moving_square

try:
    import dv_processing  # noqa: F401

    HAVE_DV = True
except ImportError:
    HAVE_DV = False

needs_dv = pytest.mark.skipif(not HAVE_DV, reason=f"dv-processing is not importable ({INSTALL_HINT})")
LOOPBACK = "127.0.0.1"
RPG = ("events", "rpg_dynamic_translation_0.49s", "events.txt")
TONIC = ("events", "aedat4", "tonic_sample.aedat4")
#: init boxes inside each recording's sensor (RPG: the "monitor" GT box of its first row)
INITS = {RPG: "46,15,52,31", TONIC: "120,80,60,60"}
#: every test process is bounded: no test waits on one longer than this
PROCESS_TIMEOUT_S = 50


# ---------------------------------------------------------------- helpers
def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((LOOPBACK, 0))
        return sock.getsockname()[1]


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "siamevent.cli", *args]


class Process:
    """A CLI subprocess whose stdout lines are collected by a thread (so reads can time out)."""

    def __init__(self, argv: list[str]):
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self.lines: queue.Queue = queue.Queue()
        self.stdout: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.stdout.append(line.rstrip("\n"))
            self.lines.put(line.rstrip("\n"))

    def wait_for_line(self, predicate, timeout: float = PROCESS_TIMEOUT_S) -> str:
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self.lines.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                raise AssertionError(f"no expected line within {timeout} s; stdout so far: {self.stdout}") from None
            if predicate(line):
                return line

    def finish(self, timeout: float = PROCESS_TIMEOUT_S) -> tuple[int, list[str], str]:
        """Wait for the exit; returns (exit code, stdout lines, stderr)."""
        try:
            self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=5)
        return self.proc.returncode, list(self.stdout), self.proc.stderr.read()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.finish(timeout=10)


def start_replay(path, port: int, *extra: str) -> Process:
    replay = Process(cli("replay", str(path), "--port", str(port), "--host", LOOPBACK, "--json", *extra))
    replay.wait_for_line(lambda line: "waiting for a client" in line)
    return replay


def track_args(source: str, out, init: str, every_ms: float, weights, *extra: str) -> list[str]:
    return ["track", source, "--init", init, "--every-ms", str(every_ms), "--out", str(out),
            "--weights", str(weights), "--threads", "1", "--json", *extra]


@pytest.fixture(scope="module")
def small_weights(tmp_path_factory):
    torch.manual_seed(0)
    root = tmp_path_factory.mktemp("live_weights")
    return save_checkpoint(root / "model.pt", SiamEventNet(SMALL_MODEL), ExperimentConfig(name="test", model=SMALL_MODEL))


def offline_boxes(path, init: str, every_ms: float, weights, out) -> str:
    assert main(track_args(str(path), out, init, every_ms, weights)) == 0
    return out.read_text()


def assert_rows_match_offline(live_text: str, records: list[dict], offline_text: str) -> None:
    """Live rows equal the file run's, row for row; on a machine so busy that an update was
    skipped, the rows before the first skip (after it the windows differ by design)."""
    live, offline = live_text.splitlines(), offline_text.splitlines()
    assert len(records) == len(live)
    first_skip = next((i for i, r in enumerate(records) if r["skipped"]), None)
    if first_skip is None:
        assert live == offline
    else:
        assert first_skip >= 1 and live[:first_skip] == offline[:first_skip]


def last_json(lines: list[str]) -> dict:
    return json.loads(lines[-1])


def assert_complete_box_file(path, rows: int) -> None:
    text = path.read_text()
    assert len(text.splitlines()) == rows and (rows == 0 or text.endswith("\n"))
    if rows:
        boxes = read_boxes(path)
        assert boxes.shape == (rows, 4) and np.all(np.isfinite(boxes))


# ---------------------------------------------------------------- no dv-processing needed
def test_parse_live_input():
    assert parse_live_input("dv://127.0.0.1:7777") == LiveInput("dv", host="127.0.0.1", port=7777)
    assert parse_live_input("dv://[::1]:80") == LiveInput("dv", host="::1", port=80)
    assert str(parse_live_input("dv://[::1]:80")) == "dv://[::1]:80"  # brackets kept in every message
    with pytest.raises(LiveStreamError, match="in brackets"):
        parse_live_input("dv://::1:80")
    assert parse_live_input("camera") == LiveInput("camera")
    assert parse_live_input("camera:DXA00093") == LiveInput("camera", serial="DXA00093")
    assert str(parse_live_input("dv://127.0.0.1:7777")) == "dv://127.0.0.1:7777"
    for bad in ("dv://127.0.0.1", "dv://:7777", "dv://127.0.0.1:0", "dv://127.0.0.1:65536",
                "dv://127.0.0.1:77x", "dv://127.0.0.1:7777/path", "camera:", "udp://127.0.0.1:7777"):
        with pytest.raises(LiveStreamError, match="malformed live input"):
            parse_live_input(bad)
    assert is_live_input("dv://x:1") and is_live_input("camera") and is_live_input("camera:1")
    assert not is_live_input("recording.aedat4") and not is_live_input("./camera") and not is_live_input("cameras")


def test_update_clock_gives_the_every_ms_rows_of_a_file():
    t_first, t_last, step = 1_234, 1_234 + 487_000, 20_000
    expected = timestamps_every(t_first, t_last, step / 1000)
    clock = UpdateClock(t_first, step)
    assert [clock.time(k) for k in range(clock.last_within(t_last) + 1)] == expected.tolist()
    assert clock.last_within(clock.time(3)) == 3  # an update exactly at the last event is a row, as on a file
    assert clock.newest_complete(clock.time(3)) == 2  # ... but live it waits for a later event
    assert clock.newest_complete(clock.time(3) + 1) == 3
    assert clock.newest_complete(t_first) == -1


class MemorySource(EventSource):
    """Batches of an in-memory stream; ``release(j)`` says whether batch ``j`` may be handed out yet."""

    def __init__(self, stream, edges, release=lambda j: True):
        super().__init__()
        self.name, self.width, self.height = "memory", stream.width, stream.height
        self._batches = [stream.slice_time_right_closed(a, b) for a, b in zip(edges[:-1], edges[1:])]
        self._next = 0
        self._release = release

    def _next_batch(self):
        if self._next < len(self._batches) and self._release(self._next):
            self._next += 1
            return self._batches[self._next - 1]
        return None

    def is_running(self) -> bool:
        return self._next < len(self._batches)


class RowCounter:
    """A ``json_lines`` sink that records the rows, so a source can wait for them."""

    def __init__(self):
        self.records = []

    def write(self, text: str) -> None:
        self.records.extend(json.loads(line) for line in text.splitlines() if line)

    def flush(self) -> None:
        pass


def test_loop_in_lockstep_matches_the_file_run_and_keeps_memory_bounded(tmp_path):
    stream, boxes, _ = moving_square(num_steps=60, speed_px=1.0)
    step = 20_000
    times = timestamps_every(stream.t_first, stream.t_last, step / 1000)
    expected = [r[1] for r in make_tracker().track(stream, boxes[0], times)]
    # batch j ends at T_{j-1}; it is released only once row j - 2 is written, so the loop never falls behind
    edges = [stream.t_first - 1, *times.tolist(), stream.t_last]
    rows = RowCounter()
    source = MemorySource(stream, edges, release=lambda j: len(rows.records) >= j - 1)
    out = tmp_path / "live.txt"
    summary = run_live(source, make_tracker(), boxes[0], step / 1000, out, json_lines=rows)
    assert summary["stopped"] == "end of stream" and summary["skipped"] == 0
    assert summary["rows"] == len(times) == len(rows.records)
    assert out.read_text() == "".join(box_line(b) + "\n" for b in expected)
    assert [r["t_us"] for r in rows.records] == times.tolist()
    assert all(r["skipped"] == 0 and r["latency_ms"] >= 0 for r in rows.records)
    # only the windows still needed are kept: two windows' worth, not the stream
    per_window = max(len(stream.slice_time_right_closed(a, b)) for a, b in zip(edges[:-1], edges[1:]))
    assert summary["buffer_peak_events"] <= 2 * per_window < len(stream) / 10


def test_loop_keeps_the_events_a_search_reach_needs(tmp_path):
    stream, boxes, _ = moving_square(num_steps=20, speed_px=1.0)
    step, reach = 20_000, 60_000
    times = timestamps_every(stream.t_first, stream.t_last, step / 1000)

    def reaching():
        return make_tracker(max_search_density=2.0, search_reach_us=reach)

    expected = [r[1] for r in reaching().track(stream, boxes[0], times)]
    assert expected != [r[1] for r in make_tracker(max_search_density=2.0).track(stream, boxes[0], times)]
    edges = [stream.t_first - 1, *times.tolist(), stream.t_last]
    rows = RowCounter()
    source = MemorySource(stream, edges, release=lambda j: len(rows.records) >= j - 1)
    out = tmp_path / "live.txt"
    summary = run_live(source, reaching(), boxes[0], step / 1000, out, json_lines=rows)
    assert summary["rows"] == len(times) and summary["skipped"] == 0
    assert out.read_text() == "".join(box_line(b) + "\n" for b in expected)


def test_loop_behind_skips_to_the_newest_update_with_the_whole_window(tmp_path):
    stream, boxes, _ = moving_square(num_steps=10)
    step = 20_000
    times = timestamps_every(stream.t_first, stream.t_last, step / 1000)
    # everything arrives in one batch: the init, then only the newest update is due
    source = MemorySource(stream, [stream.t_first - 1, stream.t_last])
    rows = RowCounter()
    summary = run_live(source, make_tracker(), boxes[0], step / 1000, tmp_path / "live.txt", json_lines=rows)
    assert summary["rows"] == 2 and summary["skipped"] == len(times) - 2
    assert rows.records[1]["t_us"] == times[-1] and rows.records[1]["skipped"] == len(times) - 2
    reference = make_tracker()
    reference.init(reference.init_events(stream, int(times[0])), boxes[0], int(times[0]))
    box = reference.update(reference.window(stream, int(times[0]), int(times[-1])), int(times[-1]))
    assert read_boxes(tmp_path / "live.txt")[1].tolist() == [float(f"{v:.2f}") for v in box]


def test_missing_dv_processing_names_the_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "dv_processing", None)  # import now fails
    with pytest.raises(LiveStreamError, match=r'pip install "siamevent\[live\]"'):
        require_dv()
    assert main(["track", "dv://127.0.0.1:9", "--init", "1,1,4,4", "--every-ms", "10", "--out", "x.txt"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'pip install "siamevent[live]"' in err


def test_file_input_rejects_live_only_options(tmp_path, capsys):
    path = tmp_path / "e.npz"
    from siamevent.events.io import write_events

    write_events(moving_square(num_steps=2)[0], path)
    assert main(["track", str(path), "--init", "1,1,4,4", "--every-ms", "10", "--out", str(tmp_path / "b.txt"),
                 "--duration-s", "3"]) == 1
    assert "apply to live inputs" in capsys.readouterr().err


@pytest.mark.parametrize("url", ["dv://127.0.0.1", "dv://127.0.0.1:99999", "dv://:7777", "dv://127.0.0.1:7a"])
def test_malformed_dv_url_is_a_one_line_error(url, tmp_path, capsys):
    assert main(["track", url, "--init", "1,1,4,4", "--every-ms", "10", "--out", str(tmp_path / "b.txt")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "malformed live input" in err and "Traceback" not in err


# ---------------------------------------------------------------- dv-processing
@needs_dv
def test_aedat4_through_dv_processing_matches_our_reader(shared_data):
    from siamevent.live.sources import read_with_dv

    path = shared_data.joinpath(*TONIC)
    ours, theirs = read_events(path), read_with_dv(path)
    assert (theirs.width, theirs.height) == (ours.width, ours.height)
    assert np.array_equal(theirs.events, ours.events)  # event for event: x, y, t, p
    info = describe_events(path)
    summary = theirs.summary()
    for key in ("num_events", "width", "height", "t_first_us", "t_last_us", "duration_us", "num_positive",
                "sum_x", "sum_y", "event_rate_hz"):
        assert summary[key] == info[key], key
    assert int((theirs.t - theirs.t_first).sum()) == info["sum_t_minus_first"]


@needs_dv
@pytest.mark.parametrize("recording,reader", [(RPG, "process"), (TONIC, "process"), (TONIC, "thread")],
                         ids=["rpg", "tonic", "tonic-thread-reader"])
def test_live_at_1x_equals_the_file_run(recording, reader, shared_data, small_weights, tmp_path):
    path = shared_data.joinpath(*recording)
    port = free_port()
    replay = start_replay(path, port)
    live = Process(cli(*track_args(f"dv://{LOOPBACK}:{port}", tmp_path / "live.txt", INITS[recording], 50,
                                   small_weights, "--json-lines", "--live-reader", reader)))
    rc, lines, err = live.finish()
    assert rc == 0, err
    summary = last_json(lines)
    replay_rc, replay_lines, _ = replay.finish()
    assert replay_rc == 0 and last_json(replay_lines)["events"] == len(read_events(path))
    assert summary["stopped"] == "end of stream" and summary["template"] in ("events", "first_window")
    assert summary["sensor"] == list(read_events(path).sensor_size)
    records = [json.loads(line) for line in lines if line.startswith('{"t_us"')]
    assert len(records) == summary["rows"] and all(r["latency_ms"] >= 0 for r in records)
    assert sum(r["skipped"] for r in records) == summary["skipped"]
    expected = offline_boxes(path, INITS[recording], 50, small_weights, tmp_path / "offline.txt")
    if summary["skipped"] == 0:
        assert len(records) == len(expected.splitlines())
    assert_rows_match_offline((tmp_path / "live.txt").read_text(), records, expected)


@needs_dv
def test_late_client_loses_nothing(shared_data, small_weights, tmp_path):
    path = shared_data.joinpath(*RPG)
    port = free_port()
    replay = start_replay(path, port)
    time.sleep(3.0)  # the server waits; it must not have started the clock
    live = Process(cli(*track_args(f"dv://{LOOPBACK}:{port}", tmp_path / "live.txt", INITS[RPG], 50, small_weights,
                                   "--json-lines")))
    rc, lines, err = live.finish()
    assert rc == 0, err
    replay_rc, replay_lines, _ = replay.finish()
    served = last_json(replay_lines)
    assert replay_rc == 0 and served["events"] == len(read_events(path))
    # packets leave at least PACKET_S apart, however many events are due (the RPG clip: 1.8 M events/s)
    assert 0 < served["packets"] <= served["seconds"] / PACKET_S + 2 and served["cpu_s"] > 0
    records = [json.loads(line) for line in lines if line.startswith('{"t_us"')]
    assert records[0]["t_us"] == read_events(path).t_first  # the first event was not lost
    expected = offline_boxes(path, INITS[RPG], 50, small_weights, tmp_path / "offline.txt")
    assert_rows_match_offline((tmp_path / "live.txt").read_text(), records, expected)


@needs_dv
def test_at_20x_the_tracker_skips_but_latency_stays_bounded(shared_data, small_weights, tmp_path):
    port = free_port()
    replay = start_replay(shared_data.joinpath(*RPG), port, "--speed", "20", "--loop")
    out = tmp_path / "live.txt"
    live = Process(cli(*track_args(f"dv://{LOOPBACK}:{port}", out, INITS[RPG], 5, small_weights,
                                   "--json-lines", "--duration-s", "6")))
    try:
        rc, lines, err = live.finish()
    finally:
        replay.stop()
    assert rc == 0, err
    summary = last_json(lines)
    assert summary["stopped"] == "duration" and summary["updates"] > 0
    assert summary["skipped"] > 0  # due every 0.25 ms of wall time: more than any tracker does
    assert err.strip().splitlines()[-1].startswith("hint: the tracker fell behind")  # torch, the default backend
    latencies = [json.loads(line)["latency_ms"] for line in lines if line.startswith('{"t_us"')]
    assert len(latencies) == summary["rows"]
    # bounded: an unbounded backlog would grow through the run instead
    assert summary["latency_p99_ms"] < 1000 and max(latencies[len(latencies) // 2:]) < 1500
    assert_complete_box_file(out, summary["rows"])


@needs_dv
def test_stream_ending_mid_run_leaves_a_complete_file(shared_data, small_weights, tmp_path):
    port = free_port()
    replay = start_replay(shared_data.joinpath(*RPG), port, "--loop")
    out = tmp_path / "live.txt"
    live = Process(cli(*track_args(f"dv://{LOOPBACK}:{port}", out, INITS[RPG], 20, small_weights, "--json-lines")))
    for _ in range(4):
        live.wait_for_line(lambda line: line.startswith('{"t_us"'))
    replay.stop()  # the server goes away mid-stream
    rc, lines, err = live.finish()
    assert rc == 0, err
    summary = last_json(lines)
    assert summary["stopped"] == "end of stream" and summary["rows"] >= 4
    assert_complete_box_file(out, summary["rows"])


@needs_dv
def test_sigint_mid_run_leaves_a_complete_file(shared_data, small_weights, tmp_path):
    port = free_port()
    replay = start_replay(shared_data.joinpath(*RPG), port, "--loop")
    out = tmp_path / "live.txt"
    live = Process(cli(*track_args(f"dv://{LOOPBACK}:{port}", out, INITS[RPG], 20, small_weights, "--json-lines")))
    try:
        for _ in range(3):
            live.wait_for_line(lambda line: line.startswith('{"t_us"'))
        live.proc.send_signal(signal.SIGINT)
        rc, lines, err = live.finish()
    finally:
        replay.stop()
    assert rc == 0 and "Traceback" not in err, err
    summary = last_json(lines)
    assert summary["stopped"] == "interrupted" and summary["rows"] >= 3
    assert_complete_box_file(out, summary["rows"])


@needs_dv
def test_nothing_listening_is_a_one_line_error(small_weights, tmp_path):
    port = free_port()  # bound and released: nothing listens there
    result = subprocess.run(cli(*track_args(f"dv://{LOOPBACK}:{port}", tmp_path / "b.txt", "1,1,4,4", 10,
                                            small_weights)),
                            capture_output=True, text=True, timeout=PROCESS_TIMEOUT_S)
    assert result.returncode == 1
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1 and "cannot connect" in err and "Traceback" not in err, err


@needs_dv
def test_missing_camera_is_a_one_line_error(small_weights, tmp_path, capsys):
    dv = require_dv()
    if dv.io.camera.discover():
        pytest.skip("a camera is plugged in; this test checks the message when there is none")
    assert main(track_args("camera", tmp_path / "b.txt", "1,1,4,4", 10, small_weights)) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot open any camera" in err


@needs_dv
def test_camera_input_tracks_the_camera_the_serial_names(shared_data, small_weights, tmp_path, monkeypatch, capsys):
    """``camera:SERIAL`` end to end, with dv's own recording reader standing in for the camera
    (the same input interface; there is no camera here): the serial reaches
    ``dv.io.camera.open``, the sensor size comes from the device, and the run ends cleanly
    with one box per processed update when the device stops."""
    dv = require_dv()
    path = shared_data.joinpath(*TONIC)
    opened = tmp_path / "opened.txt"  # a file: the camera is opened in the live reader's child process

    def open_camera(*serial):
        with open(opened, "a") as log:
            log.write(",".join(serial) + "\n")
        return dv.io.MonoCameraRecording(str(path))

    monkeypatch.setattr(dv.io.camera, "open", open_camera)
    out = tmp_path / "camera.txt"
    assert main(track_args("camera:DVX-1234", out, INITS[TONIC], 50, small_weights)) == 0
    assert opened.read_text().splitlines() == ["DVX-1234"]
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["sensor"] == list(read_events(path).sensor_size) and summary["stopped"] == "end of stream"
    rows = out.read_text().splitlines()
    assert len(rows) == summary["rows"] > 1 and rows[0] == box_line(tuple(float(v) for v in INITS[TONIC].split(",")))


@needs_dv
def test_replay_errors_are_one_line(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "missing.h5"), "--port", str(free_port())]) == 1
    assert "no such file" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.h5"), "--port", "0"]) == 1
    assert "--port must be in 1-65535" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.h5"), "--port", "7", "--speed", "0"]) == 1
    assert "--speed must be a positive number" in capsys.readouterr().err


@needs_dv
def test_a_gathering_source_decodes_several_packets_as_one_batch_event_for_event(shared_data):
    """DvInputSource.gather_s (what the child reader sets): fewer, larger batches, the same events."""
    from siamevent.live.sources import DvInputSource

    dv = require_dv()
    path = shared_data.joinpath(*TONIC)

    def batches(gather_s):
        source = DvInputSource(dv.io.MonoCameraRecording(str(path)), "recording")
        source.gather_s = gather_s
        polled = []
        while (batch := source.poll()) is not None:
            polled.append(batch.events)
        return polled

    single, gathered = batches(0.0), batches(10.0)
    assert len(gathered) < len(single) and len(single) > 1
    np.testing.assert_array_equal(np.concatenate(gathered), np.concatenate(single))
    np.testing.assert_array_equal(np.concatenate(single), read_events(path).events)


@needs_dv
def test_the_child_reader_delivers_the_whole_stream_and_stops_its_process(shared_data):
    from siamevent.live.child_reader import ChildReader, EndOfStream

    path = shared_data.joinpath(*TONIC)
    port = free_port()
    replay = start_replay(path, port)
    with ChildReader(f"dv://{LOOPBACK}:{port}") as reader:
        assert (reader.width, reader.height) == read_events(path).sensor_size
        parts, arrivals, deadline = [], [], time.monotonic() + 30
        while time.monotonic() < deadline:
            items = reader.take(0.2)
            if items and items[-1] is EndOfStream:
                items = items[:-1]
                parts += [batch.events for batch, _ in items]
                break
            parts += [batch.events for batch, _ in items]
            arrivals += [arrival for _, arrival in items]
        assert reader.take(0.0) == []  # after the end: nothing more, and no error for the finished child
        process = reader._process
    assert not process.is_alive()
    assert replay.finish()[0] == 0
    np.testing.assert_array_equal(np.concatenate(parts), read_events(path).events)
    assert arrivals == sorted(arrivals) and arrivals[-1] <= time.monotonic()


@needs_dv
def test_the_child_reader_exits_when_its_parent_is_killed(shared_data):
    """kill -9 of the tracking process leaves no reader behind: the child sees it has been orphaned."""
    path = shared_data.joinpath(*TONIC)
    port = free_port()
    replay = start_replay(path, port, "--loop")
    script = ("import sys, time\nfrom siamevent.live.child_reader import ChildReader\n"
              f"reader = ChildReader('dv://{LOOPBACK}:{port}')\nprint(reader._process.pid, flush=True)\ntime.sleep(120)\n")
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        time.sleep(1.0)
        parent.kill()
        parent.wait(timeout=10)
        assert not wait_until_ended([child], timeout=15), f"the reader process {child} is still running"
    finally:
        parent.kill()
        replay.stop()


def compiled_signatures() -> dict:
    """Every numba kernel of siamevent, with the signatures compiled (or loaded from the cache) so far."""
    from numba.core.registry import CPUDispatcher

    return {f"{name}.{attr}": len(obj.signatures) for name, module in list(sys.modules.items())
            if name.startswith("siamevent") for attr, obj in vars(module).items() if isinstance(obj, CPUDispatcher)}


def test_warm_up_leaves_no_kernel_to_compile_for_the_first_live_updates(tmp_path):
    """A live stream starts at its first event: no template at init, then one from the first
    window. With a cold numba cache each kernel the warm-up missed cost a compile of about a
    second in the first live updates, which skipped while it ran."""
    from siamevent.live.loop import warm_up
    from siamevent.tracking.config import tracker_preset
    from siamevent.tracking.siamevent_tracker import SiamEventTracker

    torch.manual_seed(0)
    tracker = SiamEventTracker(SiamEventNet(SMALL_MODEL), SMALL_MODEL, tracker_preset("fast"))
    warm_up(tracker)
    before = compiled_signatures()
    stream, boxes, _ = moving_square(num_steps=20, speed_px=1.0)
    step = 20_000
    times = timestamps_every(stream.t_first, stream.t_last, step / 1000)
    edges = [stream.t_first - 1, stream.t_first, *times[1:].tolist(), stream.t_last]  # the init sees one instant
    rows = RowCounter()
    source = MemorySource(stream, edges, release=lambda j: len(rows.records) >= j - 2)
    summary = run_live(source, tracker, boxes[0], step / 1000, tmp_path / "live.txt", json_lines=rows)
    assert summary["template"] == "first_window" and summary["rows"] > 5
    assert compiled_signatures() == before
