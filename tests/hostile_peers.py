"""Misbehaving DV peers on loopback, for the live tests: servers that send bad streams, clients that stall.

:class:`HostileServer` listens on an ephemeral port of 127.0.0.1 and hands each connection
to a behaviour (a function of the socket): silent, garbage, huge sizes, a header and
nothing more, a reset mid-stream. The clients connect to a server and read, never read,
send garbage or leave at once. Everything is bounded by timeouts and closed on exit.
"""

from __future__ import annotations

import multiprocessing
import socket
import struct
import threading
import time

import numpy as np

from siamevent.events.container import EVENT_DTYPE
from siamevent.live.dv_protocol import event_packet, io_header

LOOPBACK = "127.0.0.1"
#: no behaviour, client or wait here runs longer than this
PEER_TIMEOUT_S = 20.0
#: a read of a whole bad stream that takes longer than this has hung
CASE_TIMEOUT_S = 15.0
SENSOR = (64, 48)


def synthetic_events(n: int, seed: int = 0, t0: int = 1_000, rate_hz: float = 200_000.0) -> np.ndarray:
    """``n`` sorted events on a :data:`SENSOR`-sized sensor at about ``rate_hz``."""
    rng = np.random.default_rng(seed)
    events = np.zeros(n, dtype=EVENT_DTYPE)
    events["t"] = t0 + np.cumsum(rng.exponential(1e6 / rate_hz, n)).astype(np.int64)
    events["x"], events["y"] = rng.integers(0, SENSOR[0], n), rng.integers(0, SENSOR[1], n)
    events["p"] = rng.integers(0, 2, n)
    return events


def valid_stream(packets: int = 20, per_packet: int = 500, seed: int = 0) -> tuple[bytes, list[bytes], np.ndarray]:
    """``(header, packets, events)`` of a good DV stream."""
    events = synthetic_events(packets * per_packet, seed)
    return (io_header(*SENSOR, source="hostile"),
            [event_packet(part) for part in np.split(events, packets)], events)


def reset(sock: socket.socket) -> None:
    """Close ``sock`` with a TCP reset instead of an orderly end."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


def wait_for_peer_close(sock: socket.socket, timeout: float = PEER_TIMEOUT_S) -> None:
    """Hold the connection open, reading and dropping, until the peer leaves or ``timeout``."""
    sock.settimeout(timeout)
    try:
        while sock.recv(1 << 16):
            pass
    except OSError:
        pass


# ---------------------------------------------------------------- server behaviours
def silent(sock):
    wait_for_peer_close(sock)


def sends(data: bytes, then: str = "close", pause_s: float = 0.0):
    """A behaviour that sends ``data`` (after ``pause_s``), then closes, resets or holds the connection."""

    def behaviour(sock):
        time.sleep(pause_s)
        try:
            sock.sendall(data)
        except OSError:
            return
        if then == "reset":
            time.sleep(0.2)
            reset(sock)
        elif then == "hold":
            wait_for_peer_close(sock)

    return behaviour


class HostileServer:
    """``with HostileServer(behaviour) as server``: every connection to ``server.port`` gets ``behaviour(sock)``.

    The server is a process of its own, as a real one is: the live reader forks processes, and a
    forked copy of a connection this process had accepted would keep it open after a close or reset.
    """

    def __init__(self, behaviour):
        listener = socket.create_server((LOOPBACK, 0))
        self.port = listener.getsockname()[1]
        self.url = f"dv://{LOOPBACK}:{self.port}"
        context = multiprocessing.get_context("fork")
        self._process = context.Process(target=_serve_hostile, args=(listener, behaviour), daemon=True)
        self._process.start()
        listener.close()

    def __enter__(self) -> "HostileServer":
        return self

    def __exit__(self, *exc) -> None:
        self._process.kill()
        self._process.join(timeout=PEER_TIMEOUT_S)


def _serve_hostile(listener: socket.socket, behaviour) -> None:
    def run(sock):
        with sock:
            behaviour(sock)

    while True:
        sock, _ = listener.accept()
        threading.Thread(target=run, args=(sock,), daemon=True).start()


# ---------------------------------------------------------------- clients
def connect(port: int, host: str = LOOPBACK, timeout: float = PEER_TIMEOUT_S) -> socket.socket:
    """A connection to ``host:port``, retried while nothing listens yet."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return socket.create_connection((host, port), timeout=timeout)
        except ConnectionRefusedError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.02)


class ReadingClient:
    """Reads everything on a thread; ``gaps_s`` is the longest silence between two reads after the first."""

    def __init__(self, port: int, host: str = LOOPBACK):
        self.sock = connect(port, host)
        self.data = bytearray()
        self.longest_gap_s = 0.0
        self.ended = ""
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        last = None
        try:
            while chunk := self.sock.recv(1 << 16):
                now = time.monotonic()
                if last is not None:
                    self.longest_gap_s = max(self.longest_gap_s, now - last)
                last = now
                self.data += chunk
            self.ended = "closed"
        except ConnectionResetError:
            self.ended = "reset"
        except OSError as exc:
            self.ended = f"error: {exc}"

    def finish(self, timeout: float = PEER_TIMEOUT_S) -> "ReadingClient":
        self._thread.join(timeout)
        self.sock.close()
        return self


class StalledClient:
    """Connects and never reads; with ``garbage`` it sends junk as fast as the server takes it."""

    def __init__(self, port: int, garbage: bool = False, seed: int = 0):
        self.sock = connect(port)
        self._stop = threading.Event()
        self._thread = None
        if garbage:
            junk = np.random.default_rng(seed).bytes(1 << 14)
            self._thread = threading.Thread(target=self._spam, args=(junk,), daemon=True)
            self._thread.start()

    def _spam(self, junk: bytes) -> None:
        self.sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                self.sock.send(junk)
            except socket.timeout:
                continue
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.sock.close()


def probe(port: int, host: str = LOOPBACK) -> None:
    """Connect and leave at once, as a port scanner or a health check does."""
    connect(port, host).close()


def read_all(url: str, timeout: float = CASE_TIMEOUT_S) -> np.ndarray:
    """Every event of the stream at ``url`` through a :class:`ChildReader` (relay included); its errors are raised."""
    from siamevent.live.child_reader import ChildReader, EndOfStream

    deadline = time.monotonic() + timeout
    parts = []
    with ChildReader(url) as reader:
        while time.monotonic() < deadline:
            items = reader.take(0.1)
            parts += [item[0].events for item in items if item is not EndOfStream]
            if items and items[-1] is EndOfStream:
                return np.concatenate(parts) if parts else np.zeros(0, dtype=EVENT_DTYPE)
    raise AssertionError(f"{url}: no end of stream within {timeout} s (a hang)")
