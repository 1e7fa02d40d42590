"""The live path against hostile peers, on loopback: servers that send bad streams, clients that stall.

The peers are in ``hostile_peers.py``. Reader tests open :class:`ChildReader` (the relay and
the reader child are forked, so a patched timeout reaches them); the CLI tests run ``main``
in this process with a small random network, and ``siamevent replay`` as a subprocess.
"""

from __future__ import annotations

import json
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from hostile_peers import (CASE_TIMEOUT_S, LOOPBACK, SENSOR, HostileServer, ReadingClient, StalledClient, connect,
                           probe, read_all, reset, sends, silent, synthetic_events, valid_stream)
from siamevent.cli import main
from siamevent.events.container import EventStream
from siamevent.events.io import write_events
from siamevent.live import LiveStreamError
from siamevent.live import server as server_module
from siamevent.live.server import EventStreamServer
from test_dv_protocol import parse_stream
from test_live import (Process, cli, free_port, last_json, needs_dv, small_weights,  # noqa: F401 (a fixture)
                       start_replay, track_args)

INIT = "20,14,20,16"


def synthetic_file(path, seconds: float = 1.0, rate_hz: float = 100_000.0):
    events = synthetic_events(int(seconds * rate_hz), rate_hz=rate_hz)
    write_events(EventStream(events, *SENSOR), path)
    return path


# ---------------------------------------------------------------- the server's clients
def test_a_client_that_never_reads_or_sends_garbage_holds_up_nobody(monkeypatch):
    monkeypatch.setattr(server_module, "MAX_BACKLOG_BYTES", 2 << 20, raising=False)
    server = EventStreamServer(LOOPBACK, free_port(), *SENSOR, source="t")
    port = server.port
    readers, stalled = [], []
    try:
        readers.append(ReadingClient(port))
        stalled.append(StalledClient(port))
        readers.append(ReadingClient(port))
        stalled.append(StalledClient(port, garbage=True))
        deadline = time.monotonic() + 10
        while server.client_count < 4 and time.monotonic() < deadline:
            server.accept(timeout_s=0.05)
        assert server.client_count == 4
        events = synthetic_events(2_000)
        sent, start = 0, time.monotonic()
        while time.monotonic() - start < 2.5:  # 16 MB/s: the stalled clients' buffers fill at once
            server.send_events(events)
            sent += len(events)
            server.accept(timeout_s=0.002)
        assert server.dropped == 2 and server.client_count == 2
    finally:
        server.close()
        for client in stalled:
            client.close()
    for reader in readers:
        reader.finish()
        assert reader.ended == "closed" and reader.longest_gap_s < 1.0, reader.longest_gap_s
        assert len(parse_stream(bytes(reader.data))[1]) == sent


def test_lag_stats_are_bounded_and_near_the_exact_percentile():
    from siamevent.live.replay import LagStats

    rng = np.random.default_rng(0)
    lags = rng.lognormal(-6, 1.5, 200_000)
    stats = LagStats()
    size = stats._counts.nbytes
    for lag in lags:
        stats.add(float(lag))
    assert stats._counts.nbytes == size < 64_000  # the same few KB after any number of packets
    assert stats.quantile_s(0.99) == pytest.approx(np.percentile(lags, 99), rel=0.01)
    assert stats.max_s == lags.max() and LagStats().quantile_s(0.99) is None


def test_replay_failing_mid_file_resets_its_clients(monkeypatch):
    from siamevent.errors import EventFormatError
    from siamevent.live import replay

    events = synthetic_events(30_000)

    def failing(path, size):  # three good chunks, then a corrupt part of the file
        for start in range(0, 3 * size, size):
            yield EventStream(events[start:start + size], *SENSOR)
        raise EventFormatError(path, "bad bytes at offset 4096")

    monkeypatch.setattr(replay, "iter_event_chunks", failing)
    port, failure = free_port(), []

    def serve():
        try:
            replay.serve_recording("x.raw", port, host=LOOPBACK, speed=20.0, chunk_size=5_000)
        except EventFormatError as exc:
            failure.append(exc)

    server = threading.Thread(target=serve, daemon=True)
    server.start()
    client = ReadingClient(port)
    server.join(timeout=CASE_TIMEOUT_S)
    client.finish()
    assert failure and client.ended == "reset"  # not "closed": the client must not take it for a whole stream
    assert len(parse_stream(bytes(client.data))[1]) <= 15_000


def replay_summary(replay: Process) -> dict:
    """The JSON summary of a replay run that ended cleanly."""
    rc, lines, err = replay.finish()
    assert rc == 0, err
    return last_json(lines)


@needs_dv
def test_a_probe_does_not_start_playback_and_a_later_client_gets_everything(tmp_path):
    path = synthetic_file(tmp_path / "e.npz")
    port = free_port()
    replay = start_replay(path, port)
    try:
        probe(port)
        time.sleep(1.5)
        client = ReadingClient(port).finish()
        summary = replay_summary(replay)
    finally:
        replay.stop()
    assert summary["events"] == 100_000 and summary["stopped"] == "end of file" and summary["dropped_clients"] == 1
    assert len(parse_stream(bytes(client.data))[1]) == 100_000


@needs_dv
@pytest.mark.parametrize("once", [False, True], ids=["serving-on", "once"])
def test_replay_starts_over_for_the_next_client_unless_once(once, tmp_path):
    path = synthetic_file(tmp_path / "e.npz")
    port = free_port()
    replay = start_replay(path, port, *(["--once"] if once else []))
    try:
        leaving = connect(port)
        time.sleep(0.5)  # playback has started for it
        leaving.close()
        if not once:
            time.sleep(0.5)
            client = ReadingClient(port).finish()
        summary = replay_summary(replay)
    finally:
        replay.stop()
    if once:
        assert summary["stopped"] == "clients gone" and summary["restarts"] == 0
    else:
        assert summary["stopped"] == "end of file" and summary["restarts"] == 1 and summary["events"] == 100_000
        assert len(parse_stream(bytes(client.data))[1]) == 100_000


def ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6) as sock:
            sock.bind(("::1", 0))
        return True
    except OSError:
        return False


@needs_dv
@pytest.mark.skipif(not ipv6_loopback(), reason="no IPv6 loopback here")
def test_replay_and_track_speak_ipv6(tmp_path):
    path = synthetic_file(tmp_path / "e.npz", seconds=0.5)
    with socket.socket(socket.AF_INET6) as sock:
        sock.bind(("::1", 0))
        port = sock.getsockname()[1]
    replay = Process(cli("replay", str(path), "--port", str(port), "--host", "::1"))
    try:
        line = replay.wait_for_line(lambda line: "waiting for a client" in line)
        assert f"dv://[::1]:{port};" in line
        events = read_all(f"dv://[::1]:{port}")
        assert replay.finish()[0] == 0
    finally:
        replay.stop()
    assert len(events) == 50_000


def test_replay_fuzzed_clients_hold_up_nobody_and_memory_stays_bounded(tmp_path):
    """Seeded, time-boxed: probes, stalled, garbage-sending, resetting and leaving clients beside one
    reader of a looped replay; the reader never waits long, and the server's memory stays flat."""
    path = synthetic_file(tmp_path / "e.npz", seconds=1.0, rate_hz=400_000.0)
    port = free_port()
    replay = Process(cli("replay", str(path), "--port", str(port), "--host", LOOPBACK, "--loop", "--json"))
    rng = np.random.default_rng(44)
    peers = []
    try:
        replay.wait_for_line(lambda line: "waiting for a client" in line)
        good = ReadingClient(port)
        kinds, start = [], time.monotonic()
        while time.monotonic() - start < 4.0:
            kind = ("probe", "stalled", "garbage", "reset", "read-and-leave")[int(rng.integers(5))]
            kinds.append(kind)
            if kind == "probe":
                probe(port)
            elif kind == "stalled":
                peers.append(StalledClient(port))
            elif kind == "garbage":
                peers.append(StalledClient(port, garbage=True, seed=int(rng.integers(1 << 30))))
            elif kind == "reset":
                reset(connect(port))
            else:
                peer = connect(port)
                peer.recv(int(rng.integers(1, 1 << 16)))
                peer.close()
            time.sleep(float(rng.uniform(0.0, 0.3)))
        status = open(f"/proc/{replay.proc.pid}/status").read() if sys.platform == "linux" else ""
        assert replay.proc.poll() is None  # still serving
        replay.proc.send_signal(signal.SIGTERM)
        rc, lines, err = replay.finish()
    finally:
        for peer in peers:
            peer.close()
        replay.stop()
    good.finish()
    assert rc == 0, err
    summary = last_json(lines)
    assert summary["stopped"] == "terminated" and summary["dropped_clients"] >= kinds.count("probe")
    assert good.longest_gap_s < 1.5, good.longest_gap_s
    if status:  # peak resident memory: a 5 s backlog of 6 MB/s per stalled client at most
        peak_kb = int(next(line for line in status.splitlines() if line.startswith("VmHWM")).split()[1])
        assert peak_kb < 400_000 + 35_000 * len(peers), peak_kb


# ---------------------------------------------------------------- the reader against bad servers
HEADER, PACKETS, EVENTS = valid_stream()
BAD_STREAMS = {
    "random bytes": (sends(np.random.default_rng(1).bytes(4096), then="hold"), "not a DV event stream"),
    "a 4 GB header": (sends(struct.pack("<I", 4_294_967_280) + b"\0" * 64, then="hold"), "4,294,967,280-byte header"),
    "a 2 GB packet": (sends(HEADER + struct.pack("<ii", 0, 2**31 - 1) + b"\0" * 64, then="hold"),
                      "2,147,483,647 bytes"),
    "garbage after the header": (sends(HEADER + PACKETS[0] + np.random.default_rng(2).bytes(300), then="hold"),
                                 "not a DV event stream"),
    "a reset mid-stream": (sends(HEADER + b"".join(PACKETS[:5]), then="reset"), "reset the connection"),
    "a cut mid-packet": (sends(HEADER + PACKETS[0] + PACKETS[1][:100]), "cut in the middle"),
}


@needs_dv
@pytest.mark.parametrize("name", list(BAD_STREAMS))
def test_a_bad_stream_is_a_one_line_error_soon(name):
    behaviour, message = BAD_STREAMS[name]
    start = time.monotonic()
    with HostileServer(behaviour) as server, pytest.raises(LiveStreamError, match=message) as error:
        read_all(server.url)
    assert time.monotonic() - start < CASE_TIMEOUT_S and "\n" not in str(error.value)
    assert str(error.value).startswith(server.url)


@needs_dv
def test_a_silent_server_is_named_as_no_dv_stream(monkeypatch):
    from siamevent.live import stream_guard

    monkeypatch.setattr(stream_guard, "HEADER_TIMEOUT_S", 1.0)  # the relay is forked: it sees this
    start = time.monotonic()
    with HostileServer(silent) as server, pytest.raises(LiveStreamError, match="sent nothing within 1 s"):
        read_all(server.url)
    assert time.monotonic() - start < 6


@needs_dv
def test_a_good_stream_reads_whole_through_the_relay():
    with HostileServer(sends(HEADER + b"".join(PACKETS))) as server:
        got = read_all(server.url)
    np.testing.assert_array_equal(got, EVENTS)


FUZZ = r"""
import json, resource, sys, time
import numpy as np
from hostile_peers import HostileServer, sends, valid_stream
from hostile_peers import read_all
from siamevent.errors import SiamEventError

seed, budget = int(sys.argv[1]), float(sys.argv[2])
rng = np.random.default_rng(seed)
header, packets, events = valid_stream(packets=8, per_packet=200, seed=seed)
bounds = np.cumsum([len(header)] + [len(p) for p in packets])  # frame ends
stream = header + b"".join(packets)
fields = [0] + [int(end) for end in bounds[:-1]] + [int(end) + 4 for end in bounds[:-1]] + \
         [int(end) + 8 for end in bounds[:-1]]  # header size; each packet's stream id, size, inner size
results, start = [], time.monotonic()
kinds = ["clean", "truncate", "field", "garbage", "reset", "random"]
while time.monotonic() - start < budget or len(results) < len(kinds):
    kind = kinds[len(results) % len(kinds)]
    data, then = stream, "close"
    if kind == "truncate":
        cut = int(rng.integers(1, len(stream)))
        while cut in bounds:
            cut = int(rng.integers(1, len(stream)))
        data = stream[:cut]
    elif kind == "field":
        at = fields[int(rng.integers(len(fields)))]
        value = stream[at:at + 4]
        while value == stream[at:at + 4]:
            value = rng.bytes(4)
        data = stream[:at] + value + stream[at + 4:]
    elif kind == "garbage":
        at = int(bounds[int(rng.integers(len(bounds) - 1))])
        data = stream[:at] + rng.bytes(int(rng.integers(8, 64))) + stream[at:]
    elif kind == "reset":
        data, then = stream[:int(bounds[int(rng.integers(1, len(bounds) - 1))])], "reset"
    elif kind == "random":
        data = rng.bytes(int(rng.integers(1, 4096)))
    began = time.monotonic()
    with HostileServer(sends(data, then=then)) as server:
        try:
            got = read_all(server.url, timeout=15.0)
            outcome = "whole" if len(got) == len(events) else f"{len(got)} events"
        except SiamEventError as exc:
            outcome = "error: " + str(exc)
    results.append({"kind": kind, "outcome": outcome, "seconds": round(time.monotonic() - began, 2)})
# ru_maxrss of this process would keep the peak of the process it was exec'd from: VmHWM does not
self_kb = int(next(l for l in open("/proc/self/status") if l.startswith("VmHWM")).split()[1])
peak_kb = max(self_kb, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
print(json.dumps({"results": results, "peak_kb": peak_kb}))
"""


@needs_dv
@pytest.mark.skipif(sys.platform != "linux", reason="reads its peak memory from /proc")
def test_fuzzed_streams_end_in_an_error_never_a_hang_and_memory_stays_bounded(tmp_path):
    """Seeded and time-boxed: truncations, overwritten size and id fields, inserted garbage, resets and
    random bytes, each read through the relay in a fresh process; every bad stream is an error."""
    import os
    from pathlib import Path

    tests = Path(__file__).parent
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tests), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run([sys.executable, "-c", FUZZ, "44", "4.0"], capture_output=True, text=True,
                            timeout=120, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    for case in report["results"]:
        assert case["seconds"] < CASE_TIMEOUT_S, case
        if case["kind"] == "clean":
            assert case["outcome"] == "whole", case
        else:
            assert case["outcome"].startswith("error: dv://"), case
    assert report["peak_kb"] < 300_000, report["peak_kb"]  # a 2 GB claim allocated would show


# ---------------------------------------------------------------- siamevent track dv://
@needs_dv
@pytest.mark.parametrize("name,message", [("header only", "no event arrived before the stream ended"),
                                          ("garbage after the header", "not a DV event stream"),
                                          ("a 2 GB packet", "2,147,483,647 bytes")])
def test_track_exits_non_zero_on_a_stream_without_events_or_with_bad_data(name, message, small_weights,
                                                                           tmp_path, capsys):
    behaviour = sends(HEADER) if name == "header only" else BAD_STREAMS[name][0]
    out = tmp_path / "boxes.txt"
    with HostileServer(behaviour) as server:
        assert main(track_args(server.url, out, INIT, 10, small_weights)) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err, err
    left = sorted(p.name for p in tmp_path.iterdir())  # no empty boxes file; boxes so far, if any, named
    assert left == [] or (left == ["boxes.txt.partial"] and "boxes written before it (" in err), left


def paced(data_packets, header, pause_s: float, then: str):
    def behaviour(sock):
        sock.sendall(header)
        for packet in data_packets:
            time.sleep(pause_s)
            sock.sendall(packet)
        time.sleep(0.3)
        if then == "reset":
            reset(sock)
    return behaviour


@needs_dv
def test_track_reports_a_reset_stream_and_keeps_its_boxes_in_a_named_partial(small_weights, tmp_path, capsys):
    out = tmp_path / "boxes.txt"
    out.write_text("precious\n")
    header, packets, _ = valid_stream(packets=20, per_packet=2_000)  # 20 ms a packet
    with HostileServer(paced(packets, header, 0.05, "reset")) as server:
        assert main(track_args(server.url, out, INIT, 20, small_weights)) == 1
    err = capsys.readouterr().err.strip()
    assert "reset the connection" in err and f"are in {out}.partial" in err and len(err.splitlines()) == 1, err
    assert out.read_text() == "precious\n"
    assert len((tmp_path / "boxes.txt.partial").read_text().splitlines()) > 1


@needs_dv
@pytest.mark.slow
def test_live_track_never_empties_an_existing_out(small_weights, tmp_path, capsys):
    """kill -9 mid-run leaves --out as it was; the rerun refuses the partial; a whole run replaces --out
    and, the stream ending before --duration-s, says so."""
    path = synthetic_file(tmp_path / "e.npz", seconds=1.0)
    out = tmp_path / "old.txt"
    old = "".join(f"{i},1,2,3\n" for i in range(100))
    out.write_text(old)
    port = free_port()
    replay = Process(cli("replay", str(path), "--port", str(port), "--host", LOOPBACK, "--loop"))
    try:
        replay.wait_for_line(lambda line: "waiting for a client" in line)
        live = Process(cli(*track_args(f"dv://{LOOPBACK}:{port}", out, INIT, 20, small_weights, "--json-lines")))
        for _ in range(3):
            live.wait_for_line(lambda line: line.startswith('{"t_us"'))
        live.proc.kill()
        live.finish()
    finally:
        replay.stop()
    assert out.read_text() == old
    partial = tmp_path / "old.txt.partial"
    assert len(partial.read_text().splitlines()) >= 3
    assert main(track_args(f"dv://{LOOPBACK}:{port}", out, INIT, 20, small_weights)) == 1
    assert "old.txt.partial exists" in capsys.readouterr().err
    partial.unlink()
    replay = Process(cli("replay", str(path), "--port", str(port), "--host", LOOPBACK))
    try:
        replay.wait_for_line(lambda line: "waiting for a client" in line)
        live = Process(cli(*track_args(f"dv://{LOOPBACK}:{port}", out, INIT, 20, small_weights,
                                       "--duration-s", "60")))
        rc, lines, err = live.finish()
    finally:
        replay.stop()
    assert rc == 0, err
    summary = last_json(lines)
    assert summary["stopped"] == "end of stream" and len(out.read_text().splitlines()) == summary["rows"] > 3
    assert not partial.exists()
    assert "the stream ended at t = " in err and "before --duration-s 60" in err


@needs_dv
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_live_every_ms_must_be_finite(value, tmp_path, capsys):
    assert main(["track", "dv://127.0.0.1:9", "--init", "1,1,4,4", "--every-ms", value,
                 "--out", str(tmp_path / "b.txt")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "positive, finite number" in err and "bug" not in err
