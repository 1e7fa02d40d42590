"""Serve a recording as a DV network event stream (``dv.io.NetworkWriter``), paced in real time.

Any file siamevent reads (or a sequence directory) is read chunk by chunk with
:func:`siamevent.events.io.iter_event_chunks` and sent with the file's sensor size.
The server waits for its first client before sending, so nothing is lost. Events
are then sent when the wall clock reaches their time (times ``1 / speed``), in
packets at least :data:`PACKET_S` of wall time apart (a camera's USB transfers group
events the same way; at millions of events a second, sending whatever was due at
each turn of the loop made packets of 50 events). With ``loop`` the file repeats,
each pass shifted so the stream's time keeps increasing.

dv-processing builds an ``EventStore`` one event at a time (about 0.5 us per event
on one core), so a server converting decoded events keeps up with about 2 M events per
second of wall time. An AEDAT 4 file is therefore read by dv-processing itself
(``MonoCameraRecording``) and its stores are sent as they are, which costs next to no
CPU (its first pass; a ``--loop`` pass shifts times, so it converts).
:func:`serve_recording` reports how late it sent (``send_lag_*``).

The writer is deliberately never destroyed: ``NetworkWriter``'s destructor calls its
Python error callback from its own I/O thread while the destroying thread holds the
GIL, which deadlocks when a client is still connected (dv-processing 2.0.4). The
process must end with ``os._exit`` instead, which closes the sockets; ``siamevent
replay`` does so after printing its summary.
"""

from __future__ import annotations

import itertools
import os
import time

import numpy as np

from siamevent.errors import SiamEventError
from siamevent.events.io import DEFAULT_CHUNK_SIZE, iter_event_chunks
from siamevent.live import LiveStreamError, require_dv
from siamevent.live.loop import StopSignals
from siamevent.live.sources import events_to_dv, resolve_host

#: the shortest wall time between two packets: groups events instead of sending them one by one
PACKET_S = 0.001
#: how long the server waits, once the file is sent, for its queue to drain to the clients
DRAIN_TIMEOUT_S = 10.0
#: writers kept alive until the process ends (see the module docstring)
_OPEN_WRITERS: list = []


def _check_options(port: int, speed: float) -> None:
    if not 1 <= int(port) <= 65535:
        raise LiveStreamError(f"--port must be in 1-65535, got {port}")
    if not (np.isfinite(speed) and speed > 0):
        raise LiveStreamError(f"--speed must be a positive number, got {speed}")


def _numpy_batch(chunk, offset: int):
    """``(times, take)`` of a decoded chunk: ``take(i, j)`` converts events i..j-1 to a dv store."""
    events = chunk.events
    if offset:
        events = events.copy()
        events["t"] += offset
    return events["t"], lambda i, j: events_to_dv(events[i:j])


def _native_batches(dv, path, first):
    """The ``(times, take)`` batches of an AEDAT 4 file read by dv-processing itself, whose
    stores are sent as they are, with no event-by-event conversion; None for other files
    (or when dv-processing cannot open it as a one-camera recording)."""
    from siamevent.events.io import resolve_event_file

    resolved = resolve_event_file(path)
    if resolved.suffix.lower() != ".aedat4":
        return None
    try:
        recording = dv.io.MonoCameraRecording(str(resolved))
        if not recording.isEventStreamAvailable() or recording.getEventResolution() != (first.width, first.height):
            return None
    except RuntimeError:
        return None

    def batches():
        while True:
            store = recording.getNextEventBatch()
            if store is None:
                return
            yield store.timestamps(), lambda i, j, store=store: store.slice(i, j - i)

    return batches()


def serve_recording(path: str | os.PathLike, port: int, *, host: str = "127.0.0.1", speed: float = 1.0,
                    loop: bool = False, chunk_size: int = DEFAULT_CHUNK_SIZE, on_listening=None) -> dict:
    """Serve ``path`` on ``dv://host:port`` until the file ends (or forever with ``loop``), SIGINT or SIGTERM.

    ``on_listening(info)`` is called once the server listens, before it waits for a
    client; ``info`` has ``url``, ``width``, ``height``. Returns ``{"events",
    "packets", "passes", "seconds", "send_lag_p99_ms", "send_lag_max_ms", "stopped",
    "url", "cpu_s"}``; ``seconds`` runs from the first client's arrival, ``cpu_s`` is
    the CPU time of the serving process (all its threads, its start included).
    """
    dv = require_dv()
    _check_options(port, speed)
    url = f"dv://{host}:{port}"
    chunks = iter_event_chunks(path, chunk_size)
    first = next(chunks, None)
    while first is not None and not len(first):
        first = next(chunks, None)
    if first is None:
        raise SiamEventError(f"{path}: holds no events; nothing to replay")
    width, height = first.width, first.height
    native = _native_batches(dv, path, first)
    definition = dv.io.Stream.EventStream(0, "events", "siamevent-replay", (int(width), int(height)))
    errors = []
    try:
        writer = dv.io.NetworkWriter(resolve_host(host, url), int(port), definition,
                                     errorMessageCallback=lambda code, message: errors.append(message))
    except RuntimeError as exc:
        raise LiveStreamError(f"{url}: cannot listen ({str(exc).split(' [')[0]})") from None
    _OPEN_WRITERS.append(writer)
    if on_listening is not None:
        on_listening({"url": url, "width": width, "height": height})

    summary = {"events": 0, "packets": 0, "passes": 0, "seconds": 0.0, "send_lag_p99_ms": None,
               "send_lag_max_ms": None, "stopped": "", "url": url}
    lags = []
    with StopSignals() as signals:
        while writer.getClientCount() == 0 and signals.reason is None:
            time.sleep(0.005)
        wall0 = time.monotonic()
        t0 = first.t_first
        offset = 0  # added to the file's times in passes after the first
        us_per_s = speed * 1e6
        next_send = wall0  # packets leave at least PACKET_S apart, across the file's own batches too
        while signals.reason is None:
            pass_first = pass_last = None
            if summary["passes"] == 0:
                batches = native if native is not None else itertools.chain(
                    [_numpy_batch(first, 0)], (_numpy_batch(c, 0) for c in chunks))
            else:
                batches = (_numpy_batch(c, offset) for c in iter_event_chunks(path, chunk_size))
            for times, take in batches:
                if not len(times):
                    continue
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
                        writer.writeEvents(take(i, j))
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
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        while writer.getQueuedPacketCount() > 0 and time.monotonic() < deadline and signals.reason is None:
            time.sleep(0.01)
    if lags:
        lag_ms = np.asarray(lags) * 1000.0
        summary["send_lag_p99_ms"] = round(float(np.percentile(lag_ms, 99)), 2)
        summary["send_lag_max_ms"] = round(float(lag_ms.max()), 2)
    return summary
