"""Serve a recording as a DV network event stream, paced in real time.

Any file siamevent reads (or a sequence directory) is read chunk by chunk with
:func:`siamevent.events.io.iter_event_chunks` and sent with the file's sensor size, in
dv-processing's wire format, by :class:`~siamevent.live.server.EventStreamServer`
(plain sockets: dv-processing's own ``NetworkWriter`` keeps a core busy, and on a
2-core machine that core is the tracker's). The server waits for its first client
before sending, so nothing is lost. Events are then sent when the wall clock reaches
their time (times ``1 / speed``), in packets at least :data:`PACKET_S` of wall time
apart (a camera's USB transfers group events the same way; at millions of events a
second, sending whatever was due at each turn of the loop made packets of 50 events).
With ``loop`` the file repeats, each pass shifted so the stream's time keeps increasing.
:func:`serve_recording` reports how late it sent (``send_lag_*``) and its CPU time.
"""

from __future__ import annotations

import itertools
import os
import time

import numpy as np

from siamevent.errors import SiamEventError
from siamevent.events.io import iter_event_chunks
from siamevent.live import LiveStreamError
from siamevent.live.loop import StopSignals
from siamevent.live.server import EventStreamServer
from siamevent.live.sources import resolve_host

#: the shortest wall time between two packets: groups events instead of sending them one by one
PACKET_S = 0.001
#: events read from the file at a time: small, so reading never holds packets back (a chunk of
#: 1 M events of AEDAT 4 took up to 138 ms to decode, 20 k events at most 2 ms)
READ_CHUNK_EVENTS = 20_000


def _check_options(port: int, speed: float) -> None:
    if not 1 <= int(port) <= 65535:
        raise LiveStreamError(f"--port must be in 1-65535, got {port}")
    if not (np.isfinite(speed) and speed > 0):
        raise LiveStreamError(f"--speed must be a positive number, got {speed}")


def _shifted(chunks, offset: int):
    """The event arrays of ``chunks``, their times shifted by ``offset``."""
    for chunk in chunks:
        events = chunk.events
        if offset:
            events = events.copy()
            events["t"] += offset
        yield events


def serve_recording(path: str | os.PathLike, port: int, *, host: str = "127.0.0.1", speed: float = 1.0,
                    loop: bool = False, chunk_size: int = READ_CHUNK_EVENTS, on_listening=None) -> dict:
    """Serve ``path`` on ``dv://host:port`` until the file ends (or forever with ``loop``), SIGINT or SIGTERM.

    ``on_listening(info)`` is called once the server listens, before it waits for a
    client; ``info`` has ``url``, ``width``, ``height``. Returns ``{"events",
    "packets", "passes", "seconds", "send_lag_p99_ms", "send_lag_max_ms", "stopped",
    "url", "cpu_s", "dropped_clients"}``; ``seconds`` runs from the first client's
    arrival, ``cpu_s`` is the CPU time of the serving process (all its threads, its
    start included), ``dropped_clients`` counts the clients that went away or stalled.
    """
    _check_options(port, speed)
    url = f"dv://{host}:{port}"
    chunks = iter_event_chunks(path, chunk_size)
    first = next(chunks, None)
    while first is not None and not len(first):
        first = next(chunks, None)
    if first is None:
        raise SiamEventError(f"{path}: holds no events; nothing to replay")
    width, height = first.width, first.height
    try:
        server = EventStreamServer(resolve_host(host, url), port, width, height, source="siamevent-replay")
    except OSError as exc:
        reason = os.strerror(exc.errno) if exc.errno else str(exc)
        raise LiveStreamError(f"{url}: cannot listen ({reason})") from None
    try:
        if on_listening is not None:
            on_listening({"url": url, "width": width, "height": height})
        return {**_serve(server, path, first, chunks, speed, loop, chunk_size), "url": url}
    finally:
        server.close()


def _serve(server: EventStreamServer, path, first, chunks, speed: float, loop: bool, chunk_size: int) -> dict:
    """:func:`serve_recording`'s pacing loop, from the first client to the end (or a stop signal)."""
    summary = {"events": 0, "packets": 0, "passes": 0, "seconds": 0.0, "send_lag_p99_ms": None,
               "send_lag_max_ms": None, "stopped": ""}
    lags = []
    with StopSignals() as signals:
        while server.client_count == 0 and signals.reason is None:
            server.accept(timeout_s=0.05)
        wall0 = time.monotonic()
        t0 = first.t_first
        offset = 0  # added to the file's times in passes after the first
        us_per_s = speed * 1e6
        next_send = wall0  # packets leave at least PACKET_S apart, across the file's own batches too
        while signals.reason is None:
            pass_first = pass_last = None
            if summary["passes"] == 0:
                batches = _shifted(itertools.chain([first], chunks), 0)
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
                        time.sleep(next_send - now)
                        continue
                    stream_now = t0 + int((now - wall0) * us_per_s)  # in the stream's time
                    j = int(np.searchsorted(times, stream_now, side="right"))
                    if j > i:
                        lags.append(now - (wall0 + (int(times[i]) - t0) / us_per_s))
                        server.send_events(events[i:j])
                        summary["events"] += j - i
                        summary["packets"] += 1
                        i = j
                        next_send = now + PACKET_S
                    else:
                        next_send = wall0 + (int(times[i]) - t0) / us_per_s
                if signals.reason is not None:
                    break
            summary["passes"] += 1
            if not loop or pass_first is None:
                break
            offset += pass_last - pass_first + 1
        summary["seconds"] = round(time.monotonic() - wall0, 3)
        summary["cpu_s"] = round(time.process_time(), 3)
        summary["stopped"] = signals.reason or "end of file"
        summary["dropped_clients"] = server.dropped
    if lags:
        lag_ms = np.asarray(lags) * 1000.0
        summary["send_lag_p99_ms"] = round(float(np.percentile(lag_ms, 99)), 2)
        summary["send_lag_max_ms"] = round(float(lag_ms.max()), 2)
    return summary
