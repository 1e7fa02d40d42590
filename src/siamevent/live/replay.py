"""Serve a recording as a DV network event stream, paced in real time.

Any file siamevent reads (or a sequence directory) is read chunk by chunk with
:func:`siamevent.events.io.iter_event_chunks` and sent with the file's sensor size, in
dv-processing's wire format, by :class:`~siamevent.live.server.EventStreamServer`
(plain sockets: dv-processing's own ``NetworkWriter`` keeps a core busy, and on a
2-core machine that core is the tracker's). The server waits for its first client
(one that stays connected: a port probe does not count) before sending, so nothing is
lost; if every client leaves before the end, it waits again and starts over. Events are
then sent when the wall clock reaches their time (times ``1 / speed``), in packets at least :data:`PACKET_S` of wall time
apart (a camera's USB transfers group events the same way; at millions of events a
second, sending whatever was due at each turn of the loop made packets of 50 events).
With ``loop`` the file repeats, each pass shifted so the stream's time keeps increasing.
:func:`serve_recording` reports how late it sent (``send_lag_*``) and its CPU time.
"""

from __future__ import annotations

import itertools
import math
import os
import time

import numpy as np

from siamevent.errors import SiamEventError
from siamevent.events.io import iter_event_chunks
from siamevent.live import LiveStreamError
from siamevent.live.loop import StopSignals
from siamevent.live.server import EventStreamServer
from siamevent.live.sources import resolve_host
from siamevent.live.stream_guard import format_url

#: the shortest wall time between two packets: groups events instead of sending them one by one
PACKET_S = 0.001
#: events read from the file at a time: small, so reading never holds packets back (a chunk of
#: 1 M events of AEDAT 4 took up to 138 ms to decode, 20 k events at most 2 ms)
READ_CHUNK_EVENTS = 20_000


def _check_options(port: int, speed: float, clients: int) -> None:
    if not 1 <= int(port) <= 65535:
        raise LiveStreamError(f"--port must be in 1-65535, got {port}")
    if not (np.isfinite(speed) and speed > 0):
        raise LiveStreamError(f"--speed must be a positive number, got {speed}")
    if not int(clients) >= 1:
        raise LiveStreamError(f"--clients must be at least 1, got {clients}")


def _shifted(chunks, offset: int):
    """The event arrays of ``chunks``, their times shifted by ``offset``."""
    for chunk in chunks:
        events = chunk.events
        if offset:
            events = events.copy()
            events["t"] += offset
        yield events


class LagStats:
    """Send lags in bounded memory: counts in bins 1 % wide from 1 us to 1000 s, and the exact maximum.

    A list of every packet's lag grew by about 237 MB an hour under ``--loop``; the p99 read
    from these bins is within 1 % of the exact one.
    """

    _LOW_S, _RATIO = 1e-6, 1.01
    _BINS = int(np.ceil(np.log(1e9) / np.log(_RATIO))) + 1

    def __init__(self):
        self._counts = np.zeros(self._BINS, dtype=np.int64)
        self.count = 0
        self.max_s = 0.0

    def add(self, lag_s: float) -> None:
        index = int(math.log(max(lag_s, self._LOW_S) / self._LOW_S) / math.log(self._RATIO))
        self._counts[min(index, self._BINS - 1)] += 1
        self.count += 1
        self.max_s = max(self.max_s, lag_s)

    def quantile_s(self, q: float) -> float | None:
        if not self.count:
            return None
        index = int(np.searchsorted(np.cumsum(self._counts), q * self.count))
        centre = self._LOW_S * self._RATIO ** (index + 0.5)
        return min(centre, self.max_s) if index else min(self._LOW_S, self.max_s)


def serve_recording(path: str | os.PathLike, port: int, *, host: str = "127.0.0.1", speed: float = 1.0,
                    loop: bool = False, chunk_size: int = READ_CHUNK_EVENTS, on_listening=None,
                    clients: int = 1, once: bool = False) -> dict:
    """Serve ``path`` on ``dv://host:port`` until the file ends (or forever with ``loop``), SIGINT or SIGTERM.

    Playback starts once ``clients`` clients have stayed connected for
    :data:`~siamevent.live.server.SETTLE_S` (a port probe that connects and closes starts
    nothing). When every client has gone before the end, the server waits for new ones and
    starts the file again, or with ``once`` stops (``stopped: "clients gone"``).
    ``on_listening(info)`` is called once the server listens, before it waits for a
    client; ``info`` has ``url``, ``width``, ``height``. Returns ``{"events",
    "packets", "passes", "seconds", "send_lag_p99_ms", "send_lag_max_ms", "stopped",
    "url", "cpu_s", "dropped_clients", "restarts"}`` for the last playback; ``seconds`` runs
    from its start, ``cpu_s`` is the CPU time of the serving process (all its threads, its
    start included), ``dropped_clients`` counts the clients that went away or stalled, and
    ``restarts`` the playbacks started again because every client had gone.

    A failure while serving (an unreadable part of the file) resets every client's
    connection before it is raised, so that no client takes the cut stream for a whole one.
    """
    _check_options(port, speed, clients)
    url = format_url(host, port)
    first = _first_chunk(path, chunk_size)
    width, height = first[0].width, first[0].height
    try:
        server = EventStreamServer(resolve_host(host, url), port, width, height, source="siamevent-replay")
    except OSError as exc:
        reason = os.strerror(exc.errno) if exc.errno else str(exc)
        raise LiveStreamError(f"{url}: cannot listen ({reason})") from None
    try:
        if on_listening is not None:
            on_listening({"url": url, "width": width, "height": height})
        summary = {**_serve(server, path, first, speed, loop, chunk_size, clients, once), "url": url}
    except BaseException:
        server.close(abort=True)
        raise
    server.close()
    return summary


def _first_chunk(path, chunk_size: int):
    """``(first non-empty chunk, the chunks after it)`` of ``path``."""
    chunks = iter_event_chunks(path, chunk_size)
    first = next(chunks, None)
    while first is not None and not len(first):
        first = next(chunks, None)
    if first is None:
        raise SiamEventError(f"{path}: holds no events; nothing to replay")
    return first, chunks


def _serve(server: EventStreamServer, path, first, speed: float, loop: bool, chunk_size: int,
           clients: int, once: bool) -> dict:
    """:func:`serve_recording`'s playbacks: wait for the clients, play, and again while every client went away."""
    restarts = 0
    with StopSignals() as signals:
        while True:
            while server.settled_count() < clients and signals.reason is None:
                server.service(timeout_s=0.05)
            summary = _play(server, path, first, speed, loop, chunk_size, signals)
            if summary["stopped"] != "clients gone" or once or signals.reason is not None:
                break
            restarts += 1
            first = _first_chunk(path, chunk_size)
        summary["cpu_s"] = round(time.process_time(), 3)
        summary["dropped_clients"] = server.dropped
        summary["restarts"] = restarts
    return summary


def _play(server: EventStreamServer, path, first, speed: float, loop: bool, chunk_size: int, signals) -> dict:
    """One playback from the file's start, paced, until the end, a stop signal or the last client's leaving."""
    summary = {"events": 0, "packets": 0, "passes": 0, "seconds": 0.0, "send_lag_p99_ms": None,
               "send_lag_max_ms": None, "stopped": ""}
    lags = LagStats()
    first_chunk, chunks = first
    wall0 = time.monotonic()
    t0 = first_chunk.t_first
    offset = 0  # added to the file's times in passes after the first
    us_per_s = speed * 1e6
    next_send = wall0  # packets leave at least PACKET_S apart, across the file's own batches too
    gone = False
    while signals.reason is None and not gone:
        pass_first = pass_last = None
        if summary["passes"] == 0:
            batches = _shifted(itertools.chain([first_chunk], chunks), 0)
        else:
            batches = _shifted(iter_event_chunks(path, chunk_size), offset)
        for events in batches:
            if not len(events):
                continue
            times = np.ascontiguousarray(events["t"])  # searchsorted would copy a strided view per call
            pass_first = int(times[0]) if pass_first is None else pass_first
            pass_last = int(times[-1])
            i = 0
            while i < len(times) and signals.reason is None:
                now = time.monotonic()
                if now < next_send:
                    server.service(next_send - now)  # flushes slow clients and takes new ones meanwhile
                    continue
                stream_now = t0 + int((now - wall0) * us_per_s)  # in the stream's time
                j = int(np.searchsorted(times, stream_now, side="right"))
                if j > i:
                    lags.add(now - (wall0 + (int(times[i]) - t0) / us_per_s))
                    server.send_events(events[i:j])
                    summary["events"] += j - i
                    summary["packets"] += 1
                    i = j
                    next_send = now + PACKET_S
                else:
                    next_send = wall0 + (int(times[i]) - t0) / us_per_s
                if server.client_count == 0:
                    gone = True
                    break
            if signals.reason is not None or gone:
                break
        summary["passes"] += 1
        if not loop or pass_first is None:
            break
        offset += pass_last - pass_first + 1
    summary["seconds"] = round(time.monotonic() - wall0, 3)
    summary["stopped"] = signals.reason or ("clients gone" if gone else "end of file")
    if lags.count:
        summary["send_lag_p99_ms"] = round(lags.quantile_s(0.99) * 1000.0, 2)
        summary["send_lag_max_ms"] = round(lags.max_s * 1000.0, 2)
    return summary
