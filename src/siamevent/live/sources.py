"""Live event sources: a DV network stream (``dv://HOST:PORT``) or a camera (``camera[:SERIAL]``).

Both are dv-processing inputs (``dv.io.NetworkReader``, ``dv.io.camera.open``)
behind :class:`EventSource`: ``poll()`` returns the next batch of events as an
:class:`~siamevent.events.EventStream` (or ``None`` when nothing new has arrived),
``is_running()`` says whether more can come, and ``width`` / ``height`` come from
the stream itself.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from siamevent.errors import EventValidationError
from siamevent.events.container import EVENT_DTYPE, EventStream
from siamevent.live import LiveStreamError, require_dv
from siamevent.live.stream_guard import LOOPBACK, StreamGuard, format_url

DV_SCHEME = "dv://"
CAMERA_PREFIX = "camera"


@dataclass(frozen=True)
class LiveInput:
    """A parsed live input: ``kind`` is "dv" (``host``, ``port``) or "camera" (``serial`` or None)."""

    kind: str
    host: str | None = None
    port: int | None = None
    serial: str | None = None

    def __str__(self) -> str:
        if self.kind == "dv":
            return format_url(self.host, self.port)
        return CAMERA_PREFIX if self.serial is None else f"{CAMERA_PREFIX}:{self.serial}"


def is_live_input(text: str | os.PathLike) -> bool:
    """Whether ``text`` names a live input rather than a file (a file called ``camera`` needs ``./camera``)."""
    text = os.fspath(text)
    return text.startswith(DV_SCHEME) or text == CAMERA_PREFIX or text.startswith(CAMERA_PREFIX + ":")


def parse_live_input(text: str) -> LiveInput:
    """``dv://HOST:PORT`` or ``camera[:SERIAL]`` -> :class:`LiveInput`; anything else is a :class:`LiveStreamError`."""
    if text == CAMERA_PREFIX:
        return LiveInput("camera")
    if text.startswith(CAMERA_PREFIX + ":"):
        serial = text[len(CAMERA_PREFIX) + 1:]
        if not serial:
            raise LiveStreamError(f"malformed live input {text!r}: expected camera or camera:SERIAL")
        return LiveInput("camera", serial=serial)
    if not text.startswith(DV_SCHEME):
        raise LiveStreamError(f"malformed live input {text!r}: expected dv://HOST:PORT or camera[:SERIAL]")
    address = text[len(DV_SCHEME):]
    host, sep, port_text = address.rpartition(":")
    bracketed = host.startswith("[") and host.endswith("]")  # [::1]:7777
    if bracketed:
        host = host[1:-1]
    if not bracketed and ":" in host:
        raise LiveStreamError(f"malformed live input {text!r}: write an IPv6 address in brackets, "
                              "dv://[ADDRESS]:PORT")
    if not sep or not host or "/" in address or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise LiveStreamError(f"malformed live input {text!r}: expected dv://HOST:PORT with PORT in 1-65535")
    return LiveInput("dv", host=host, port=int(port_text))


def resolve_host(host: str, url: str) -> str:
    """An IP address (4 or 6) for ``host``."""
    try:
        return str(ipaddress.ip_address(host))
    except ValueError:
        pass
    try:
        return socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)[0][4][0]
    except (OSError, IndexError) as exc:
        raise LiveStreamError(f"{url}: cannot resolve host {host!r} ({getattr(exc, 'strerror', None) or exc})") from None


def events_from_dv(store, width: int, height: int, source: str) -> EventStream:
    """A dv ``EventStore`` -> a validated :class:`EventStream` (polarity bool -> 0/1)."""
    raw = store.numpy()
    events = np.empty(len(raw), dtype=EVENT_DTYPE)
    if len(raw):
        if int(raw["x"].min()) < 0 or int(raw["y"].min()) < 0:
            raise EventValidationError("negative pixel coordinate in a received batch", source)
        events["x"], events["y"] = raw["x"], raw["y"]
        events["t"], events["p"] = raw["timestamp"], raw["polarity"] != 0
    return EventStream(events, int(width), int(height)).validate(source)


def events_to_dv(events: np.ndarray):
    """A slice of an :data:`EVENT_DTYPE` array -> a dv ``EventStore``.

    dv-processing 2.0 builds stores only event by event (``push_back``; no
    constructor from an array): about 0.5 us per event on one core.
    """
    dv = require_dv()
    store = dv.EventStore()
    push = store.push_back
    for t, x, y, p in zip(events["t"].tolist(), events["x"].tolist(), events["y"].tolist(),
                          (events["p"] != 0).tolist()):
        push(t, x, y, p)
    return store


class EventSource(ABC):
    """A stream of event batches from one sensor of size ``width`` x ``height``."""

    name: str
    width: int
    height: int

    def __init__(self):
        self._last_t = None

    @abstractmethod
    def _next_batch(self) -> EventStream | None:
        """The next batch, or None when none is ready now."""

    @abstractmethod
    def is_running(self) -> bool:
        """False once the stream has ended (server gone, camera unplugged)."""

    def end_problem(self) -> str | None:
        """Once the stream has ended: why it did not end cleanly (None: it did, or the source cannot tell)."""
        return None

    def poll(self) -> EventStream | None:
        """The next batch of events (time never decreasing across batches), or None when none is ready."""
        batch = self._next_batch()
        if batch is None or not len(batch):
            return None
        if self._last_t is not None and batch.t_first < self._last_t:
            raise EventValidationError(
                f"time goes backwards between received batches ({self._last_t} -> {batch.t_first} us)", self.name
            )
        self._last_t = batch.t_last
        return batch

    def close(self) -> None:
        """Release the connection or device."""

    def __enter__(self) -> "EventSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DvInputSource(EventSource):
    """Any dv-processing input with an event stream: ``NetworkReader`` or a camera.

    With ``gather_s > 0`` one :meth:`poll` also takes the packets that follow for up to that
    long and decodes them as one batch (a stream of many small packets costs a decode each).
    """

    #: seconds one poll keeps taking further packets into its batch (0: one packet a poll)
    gather_s: float = 0.0

    def __init__(self, dv_input, name: str, guard: StreamGuard | None = None):
        super().__init__()
        self.name = name
        self._input = dv_input
        self._guard = guard
        if not dv_input.isEventStreamAvailable():
            raise LiveStreamError(f"{name}: the stream carries no events")
        resolution = dv_input.getEventResolution()
        if resolution is None:
            raise LiveStreamError(f"{name}: the stream does not give its sensor size")
        self.width, self.height = int(resolution[0]), int(resolution[1])
        if self.width <= 0 or self.height <= 0:
            raise LiveStreamError(f"{name}: the stream gives an empty sensor size {self.width}x{self.height}")

    def _next_batch(self) -> EventStream | None:
        store = self._input.getNextEventBatch()
        if store is None:
            return None
        deadline = time.monotonic() + self.gather_s
        while self.gather_s > 0 and time.monotonic() < deadline:
            more = self._input.getNextEventBatch()
            if more is None:
                break
            try:
                store.add(more)  # shallow: the packets' memory is shared, not copied
            except IndexError:  # dv refuses a store that starts before this one ends
                raise EventValidationError(
                    f"time goes backwards between received batches ({store.getHighestTime()} -> "
                    f"{more.getLowestTime()} us)", self.name) from None
        return events_from_dv(store, self.width, self.height, self.name)

    def is_running(self) -> bool:
        return bool(self._input.isRunning())

    def end_problem(self) -> str | None:
        return self._guard.problem() if self._guard is not None else None

    def close(self) -> None:
        self._input = None
        if self._guard is not None:
            self._guard.close()


def open_guard(host: str, port: int):
    """A :class:`~siamevent.live.stream_guard.StreamGuard` relaying the DV stream at ``host:port``."""
    from siamevent.live.stream_guard import StreamGuard

    url = format_url(host, port)
    return StreamGuard(resolve_host(host, url), port, url=url)


def open_network(host: str, port: int, relay_port: int | None = None) -> DvInputSource:
    """Connect to a DV network event stream (``dv.io.NetworkReader``) through a :class:`StreamGuard`.

    With ``relay_port`` the guard runs elsewhere (:class:`~siamevent.live.child_reader.ChildReader`
    starts it in the tracking process) and listens there; otherwise this call starts one.
    """
    dv = require_dv()
    url = format_url(host, port)
    guard = None
    if relay_port is None:
        guard = open_guard(host, port)
        relay_port = guard.port
    try:
        reader = dv.io.NetworkReader(LOOPBACK, int(relay_port))
    except RuntimeError as exc:
        problem = guard.problem() if guard is not None else None
        if guard is not None:
            guard.close()
        reason = str(exc).split(" [")[0]  # drop boost's source location
        raise LiveStreamError(problem or f"{url}: cannot read the stream's header ({reason})") from None
    try:
        return DvInputSource(reader, url, guard)
    except LiveStreamError:
        if guard is not None:
            guard.close()
        raise


def open_camera(serial: str | None = None) -> DvInputSource:
    """Open a camera through ``dv.io.camera.open``: the first one found, or the one with ``serial``."""
    dv = require_dv()
    name = CAMERA_PREFIX if serial is None else f"{CAMERA_PREFIX}:{serial}"
    try:
        camera = dv.io.camera.open() if serial is None else dv.io.camera.open(serial)
    except (RuntimeError, IndexError):
        found = ", ".join(str(d) for d in dv.io.camera.discover()) or "none"
        wanted = "any camera" if serial is None else f"a camera with serial {serial!r}"
        raise LiveStreamError(f"{name}: cannot open {wanted} (cameras found: {found}); plug one in, or use dv://HOST:PORT") from None
    return DvInputSource(camera, name)


def open_source(text: str, relay_port: int | None = None) -> DvInputSource:
    """Open the live input ``text``: ``dv://HOST:PORT`` (through a relay on ``relay_port``, if given)
    or ``camera[:SERIAL]``."""
    spec = parse_live_input(text)
    require_dv()  # a missing extra is reported before anything else
    if spec.kind == "dv":
        return open_network(spec.host, spec.port, relay_port)
    return open_camera(spec.serial)


def read_with_dv(path: str | os.PathLike) -> EventStream:
    """Every event of an AEDAT 4 file, decoded by dv-processing (``dv.io.MonoCameraRecording``).

    A cross-check of siamevent's own AEDAT 4 reader (tests/test_live.py).
    """
    dv = require_dv()
    path = os.fspath(path)
    try:
        recording = dv.io.MonoCameraRecording(path)
    except RuntimeError as exc:
        raise LiveStreamError(f"{path}: dv-processing cannot open it ({str(exc).splitlines()[0]})") from None
    resolution = recording.getEventResolution()
    if resolution is None:
        raise LiveStreamError(f"{path}: the recording has no event stream")
    width, height = int(resolution[0]), int(resolution[1])
    parts = []
    while recording.isRunning():
        store = recording.getNextEventBatch()
        if store is None:
            break
        parts.append(events_from_dv(store, width, height, path).events)
    events = np.concatenate(parts) if parts else np.zeros(0, dtype=EVENT_DTYPE)
    return EventStream(events, width, height).validate(path)
