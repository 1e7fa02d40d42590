"""The DV network stream written by hand (siamevent.live.dv_protocol, siamevent.live.server), on loopback.

What dv-processing's NetworkWriter sends is captured on a raw socket and compared byte
for byte; what our server sends is read back with dv-processing's NetworkReader. Both
need dv-processing and skip without it; the layout checks do not.
"""

from __future__ import annotations

import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from siamevent.events.container import EVENT_DTYPE
from siamevent.live.dv_protocol import WIRE_EVENT, event_packet, io_header
from siamevent.live.server import EventStreamServer
from test_live import LOOPBACK, free_port, needs_dv


def some_events(n: int, width: int, height: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    events = np.zeros(n, dtype=EVENT_DTYPE)
    events["t"] = 1_000 + np.cumsum(rng.integers(0, 50, n))
    events["x"], events["y"] = rng.integers(0, width, n), rng.integers(0, height, n)
    events["p"] = rng.integers(0, 2, n)
    return events


def test_layouts_hold_their_lengths_and_alignment():
    assert WIRE_EVENT.itemsize == 16
    for source in ("s", "siamevent-replay", "a-longer-source-name"):  # every string padding
        header = io_header(346, 260, source=source)
        assert struct.unpack_from("<I", header)[0] == len(header) - 4 and len(header) % 4 == 0
        assert header[8:12] == b"IOHE" and struct.unpack_from("<q", header, 40)[0] == -1
        assert b'<attr key="sizeX" type="int">346</attr>' in header and source.encode() in header
    events = some_events(5, 346, 260)
    packet = event_packet(events)
    stream_id, size, prefix = struct.unpack_from("<iiI", packet)
    assert (stream_id, size, prefix) == (0, len(packet) - 8, len(packet) - 12) and packet[16:20] == b"EVTS"
    wire = np.frombuffer(packet, dtype=WIRE_EVENT, offset=40)  # 8-byte aligned, as an int64 needs
    assert np.array_equal(wire["t"], events["t"]) and np.array_equal(wire["x"], events["x"])
    assert np.array_equal(wire["p"], events["p"])


# dv-processing's NetworkWriter must not be destroyed with a client connected (it deadlocks,
# siamevent.live.replay's history), and NetworkReader blocks while holding the GIL until the
# stream's header arrives: each runs in a child process of its own.
CAPTURE_WRITER = """
import os, socket, sys, time
import numpy as np
import dv_processing as dv
from siamevent.live.sources import events_to_dv
port, width, height, source, npy, out = sys.argv[1:]
events = np.load(npy)
writer = dv.io.NetworkWriter("127.0.0.1", int(port), dv.io.Stream.EventStream(0, "events", source, (int(width), int(height))))
client = socket.create_connection(("127.0.0.1", int(port)))
while writer.getClientCount() == 0:
    time.sleep(0.01)
writer.writeEvents(events_to_dv(events))
client.settimeout(1.0)
data = b""
try:
    while chunk := client.recv(1 << 16):
        data += chunk
except socket.timeout:
    pass
open(out, "wb").write(data)
sys.stdout.flush()
os._exit(0)
"""

READER = """
import sys, time
import numpy as np
import dv_processing as dv
port, out = sys.argv[1:]
reader = dv.io.NetworkReader("127.0.0.1", int(port))
print(*reader.getEventResolution(), flush=True)
batches = []
while reader.isRunning():
    store = reader.getNextEventBatch()
    if store is not None:
        batches.append(store.numpy())
    else:
        time.sleep(0.001)
np.save(out, np.concatenate(batches))
"""


def run_child(script: str, *args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", script, *map(str, args)], stdout=subprocess.PIPE, text=True)


@needs_dv
@pytest.mark.parametrize("size,source", [((480, 270), "siamevent-replay"), ((346, 260), "cam")])
def test_bytes_equal_what_dv_processings_network_writer_sends(size, source, tmp_path):
    events = some_events(300, *size)
    np.save(tmp_path / "events.npy", events)
    child = run_child(CAPTURE_WRITER, free_port(), *size, source, tmp_path / "events.npy", tmp_path / "sent.bin")
    assert child.wait(timeout=30) == 0
    assert (tmp_path / "sent.bin").read_bytes() == io_header(*size, source=source) + event_packet(events)


@needs_dv
def test_network_reader_reads_our_server_to_the_end_and_a_lost_client_is_dropped(tmp_path):
    width, height = 346, 260
    port = free_port()
    server = EventStreamServer(LOOPBACK, port, width, height, source="test")
    stream = some_events(5702, width, height)
    batches = np.split(stream, [1, 701, 5701])  # the last one after the lost client
    reader = run_child(READER, port, tmp_path / "received.npy")
    try:
        deadline = time.monotonic() + 30
        while server.client_count == 0 and time.monotonic() < deadline:
            server.accept(timeout_s=0.05)
        assert reader.stdout.readline().split() == [str(width), str(height)]
        quitter = socket.create_connection((LOOPBACK, port))  # a second client, which goes away
        server.accept(timeout_s=5.0)
        assert server.client_count == 2
        quitter.close()
        for batch in batches:  # the lost client is noticed on a send at the latest
            server.send_events(batch)
            time.sleep(0.05)
    finally:
        server.close()
    assert reader.wait(timeout=30) == 0, "the reader did not see the end of the stream"
    assert server.dropped == 1
    got = np.load(tmp_path / "received.npy")
    np.testing.assert_array_equal(got["timestamp"], stream["t"])
    np.testing.assert_array_equal(got["x"], stream["x"])
    np.testing.assert_array_equal(got["y"], stream["y"])
    np.testing.assert_array_equal(got["polarity"].astype(np.uint8), stream["p"])


def test_a_busy_port_is_an_os_error():
    port = free_port()
    first = EventStreamServer(LOOPBACK, port, 10, 10, source="a")
    try:
        with pytest.raises(OSError):
            EventStreamServer(LOOPBACK, port, 10, 10, source="b")
    finally:
        first.close()


def parse_stream(data: bytes) -> tuple[bytes, np.ndarray, int]:
    """``(IOHeader, events, packets)`` of the bytes a client received."""
    position = 4 + struct.unpack_from("<I", data)[0]
    header, batches = data[:position], []
    while position < len(data):
        _, size = struct.unpack_from("<ii", data, position)
        position += 8
        count = struct.unpack_from("<I", data, position + 28)[0]
        batches.append(np.frombuffer(data, dtype=WIRE_EVENT, count=count, offset=position + 32))
        position += size
    return header, np.concatenate(batches), len(batches)


def test_replay_serves_a_file_without_dv_processing(shared_data, monkeypatch):
    from siamevent.events.io import read_events
    from siamevent.live.replay import serve_recording
    from test_live import RPG

    monkeypatch.setitem(sys.modules, "dv_processing", None)  # importing it now fails
    path = shared_data.joinpath(*RPG)
    port, received = free_port(), []

    def client() -> None:  # connects as soon as the server listens, reads to the end of the stream
        deadline = time.monotonic() + 30
        while True:
            try:
                sock = socket.create_connection((LOOPBACK, port))
                break
            except ConnectionRefusedError:
                assert time.monotonic() < deadline
                time.sleep(0.01)
        with sock:
            sock.settimeout(30)
            while chunk := sock.recv(1 << 16):
                received.append(chunk)

    reader = threading.Thread(target=client, daemon=True)
    reader.start()
    summary = serve_recording(path, port, host=LOOPBACK, speed=4.0)
    reader.join(timeout=30)
    header, events, packets = parse_stream(b"".join(received))
    ours = read_events(path)
    assert header == io_header(ours.width, ours.height, source="siamevent-replay")
    assert summary["events"] == len(ours) and summary["packets"] == packets and summary["dropped_clients"] == 0
    for field in ("t", "x", "y", "p"):
        np.testing.assert_array_equal(events[field].astype(np.int64), getattr(ours, field).astype(np.int64))
