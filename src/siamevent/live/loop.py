"""The real-time tracking loop: a live event source in, one box per update out, with bounded latency.

Schedule. Update ``k`` falls at ``T_k = t_first + k * N`` on the stream's own clock,
``t_first`` being the first event received: the same times as ``siamevent track FILE
--every-ms N`` (:func:`siamevent.times.timestamps_every`). ``T_0`` is the
init. An update is *due* once an event later than ``T_k`` has arrived (then the
window ``(T_{k-1}, T_k]`` is complete), or when the stream ends with ``T_k`` at or
before its last event, which is how the file run ends too.

Falling behind. After each update the loop takes every batch that arrived meanwhile.
If several updates are due, it runs only the newest one, on a window covering
everything since the last processed update, and counts the others as skipped. The
backlog is thus never more than the batches of one update's run time.

Memory. The buffer keeps only the events a later window can still need: after an
update at ``T`` with the default ``since_last`` windows, those after ``T``
(``duration`` windows keep ``window_duration_us`` more, ``count`` windows their last
``window_event_count`` events).

Latency is wall-clock time from an update's due time to its box being written and
flushed. The due time is when the batch that completed the window arrived (stamped
by the reader as it received it, so time spent waiting behind another update
counts; the child-process reader stamps a batch when it asks the source for it),
or when the end of the stream was seen.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from siamevent.errors import SiamEventError, TrackingError
from siamevent.io_utils import OutputPathError, is_stream_target
from siamevent.events.container import EventStream, empty_events
from siamevent.live import LiveStreamError
from siamevent.live.child_reader import ChildReader, EndOfStream
from siamevent.live.sources import EventSource
from siamevent.threads import prefer_workqueue_threads
from siamevent.times import every_ms_step_us
from siamevent.tracking.base import TrackedBox, box_json_fields

#: how long the reader thread sleeps when the source has nothing new
POLL_S = 0.001
#: how long the main loop waits for a batch before it checks --duration-s and signals again
IDLE_WAIT_S = 0.05


def box_line(box) -> str:
    """One ``x,y,w,h`` line, formatted as :func:`siamevent.data.sequence.write_boxes` writes it."""
    return ",".join("nan" if not np.isfinite(v) else f"{v:.2f}" for v in box)


@dataclass(frozen=True)
class UpdateClock:
    """Update times ``t_first + k * step_us`` on the stream's clock."""

    t_first: int
    step_us: int

    def time(self, k: int) -> int:
        return self.t_first + k * self.step_us

    def newest_complete(self, t_seen: int) -> int:
        """The last ``k`` whose window is complete once an event at ``t_seen`` has arrived (``T_k < t_seen``); -1 if none."""
        return -1 if t_seen <= self.t_first else (t_seen - 1 - self.t_first) // self.step_us

    def last_within(self, t_last: int) -> int:
        """The last ``k`` with ``T_k <= t_last``: the final row of a file run ending at ``t_last``."""
        return -1 if t_last < self.t_first else (t_last - self.t_first) // self.step_us


class EventBuffer:
    """The received events that windows may still need, as one stream on demand."""

    def __init__(self, width: int, height: int):
        self.width, self.height = int(width), int(height)
        self._parts: list[np.ndarray] = []
        self._size = 0
        self.peak_events = 0

    def __len__(self) -> int:
        return self._size

    def append(self, batch: EventStream) -> None:
        self._parts.append(batch.events)
        self._size += len(batch)
        self.peak_events = max(self.peak_events, self._size)

    def stream(self) -> EventStream:
        if len(self._parts) > 1:
            self._parts = [np.concatenate(self._parts)]
        events = self._parts[0] if self._parts else empty_events()
        return EventStream(events, self.width, self.height)

    def discard_through(self, t_us: int) -> None:
        """Drop the events at or before ``t_us``."""
        stream = self.stream()
        self._keep(stream.events[stream.search_time(t_us, "right"):])

    def keep_last_through(self, count: int, t_us: int) -> None:
        """Drop the events at or before ``t_us`` except the last ``count`` of them."""
        stream = self.stream()
        end = stream.search_time(t_us, "right")
        self._keep(stream.events[max(end - int(count), 0):])

    def _keep(self, events: np.ndarray) -> None:
        # a copy, so the dropped events' memory is freed rather than kept alive by a view
        self._parts = [events.copy()] if len(events) else []
        self._size = len(events)


def trim_buffer(buffer: EventBuffer, tracker, t_done: int, step_us: int) -> None:
    """Keep what the windows after an update at ``t_done`` can need (their times are ``>= t_done + step``)."""
    config = getattr(tracker, "config", None)
    mode = getattr(config, "window_mode", "since_last")
    if mode == "duration":
        buffer.discard_through(min(t_done, t_done + step_us - int(config.window_duration_us)))
    elif mode == "count":
        buffer.keep_last_through(int(config.window_event_count), t_done)
    else:
        buffer.discard_through(min(t_done, t_done + step_us - int(getattr(config, "reach_us", 0))))



class BatchFeed:
    """Reads the source on a thread and stamps each batch with its arrival time (``time.monotonic``)."""

    def __init__(self, source: EventSource, poll_s: float = POLL_S):
        self._source = source
        self._poll_s = poll_s
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="siamevent-live-reader", daemon=True)

    def __enter__(self) -> "BatchFeed":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _read(self) -> None:
        try:
            while not self._stop.is_set():
                batch = self._source.poll()
                if batch is not None:
                    self._queue.put((batch, time.monotonic()))
                elif self._source.is_running():
                    self._stop.wait(self._poll_s)
                else:
                    # the stream closed; take what it had delivered before closing
                    while (batch := self._source.poll()) is not None:
                        self._queue.put((batch, time.monotonic()))
                    problem = self._source.end_problem()
                    self._queue.put(LiveStreamError(problem) if problem else EndOfStream)
                    return
        except BaseException as exc:  # handed to the main thread, which raises it
            self._queue.put(exc)

    def take(self, wait_s: float) -> list:
        """Everything that has arrived, waiting up to ``wait_s`` for the first item."""
        items = []
        try:
            items.append(self._queue.get(timeout=wait_s) if wait_s > 0 else self._queue.get_nowait())
            while True:
                items.append(self._queue.get_nowait())
        except queue.Empty:
            pass
        for item in items:
            if isinstance(item, BaseException):
                raise item
        return items


class StopSignals:
    """SIGINT / SIGTERM set ``reason`` instead of interrupting, so the run ends between updates."""

    NAMES = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated"}

    def __init__(self):
        self.reason: str | None = None
        self._saved = {}

    def _handle(self, signum, frame) -> None:
        self.reason = self.NAMES.get(signum, "stopped")

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for signum in self.NAMES:
                self._saved[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._saved.items():
            signal.signal(signum, handler)


def partial_path(out) -> Path:
    """Where a live run writes its boxes until it ends: ``BOXES.txt.partial`` beside ``BOXES.txt``."""
    out = Path(out)
    return out.with_name(out.name + ".partial")


def check_live_output(out) -> Path | None:
    """:func:`partial_path` of ``out``; an error if it exists (nothing overwrites what the user may need).
    None for a device or FIFO, which is written in place."""
    if is_stream_target(out):
        return None
    partial = partial_path(out)
    if partial.exists() or partial.is_symlink():
        raise OutputPathError(f"--out {out}: {partial} exists (left by a run that was killed?); "
                              "move it away or remove it, then run again")
    return partial


@contextlib.contextmanager
def live_output(out) -> Iterator[TextIO]:
    """The file a live run writes its boxes to, a line at a time.

    They go to ``OUT.partial`` (which may be followed with ``tail -f``) and replace ``OUT``
    when the run ends, by the end of the stream, ``--duration-s`` or a stop signal: ``OUT``
    is never emptied while a run goes on, and a run killed outright leaves it as it was.
    On an error the boxes so far stay in ``OUT.partial``, which the error names. A device
    or FIFO (``/dev/stdout``) is written in place.
    """
    out = Path(out)
    if is_stream_target(out):
        with open(out, "w", encoding="utf-8") as handle:
            yield handle
        return
    partial = check_live_output(out)
    try:
        handle = open(partial, "x", encoding="utf-8")
    except FileExistsError:
        check_live_output(out)  # raced: word it as if it had been there before
        raise
    try:
        with handle:
            yield handle
    except BaseException as exc:
        if partial.stat().st_size == 0:
            partial.unlink()
        elif isinstance(exc, SiamEventError):
            rows = len(partial.read_text(encoding="utf-8").splitlines())
            raise LiveStreamError(f"{exc}; the boxes written before it ({rows} rows) are in {partial}") from exc
        raise
    os.replace(partial, out)


def _p99_ms(seconds: list) -> float | None:
    return round(float(np.percentile(np.asarray(seconds) * 1000.0, 99)), 2) if seconds else None


@dataclass
class LiveRun:
    """What one live run did; :meth:`summary` is what ``siamevent track`` prints."""

    out: str
    sensor: tuple[int, int]
    step_us: int
    t_first: int | None = None
    #: the last event's time, and the run's wall time from the connection to its end
    t_last: int | None = None
    wall_s: float = 0.0
    rows: int = 0
    skipped: int = 0
    stopped: str = ""
    latencies_s: list = field(default_factory=list)
    compute_s: list = field(default_factory=list)
    compute_cpu_s: list = field(default_factory=list)
    first_row_wall: float | None = None
    last_row_wall: float | None = None
    buffer_peak_events: int = 0
    paused: int = 0
    #: what built the template: "events" (those up to the first event), "first_window" or "none"
    template: str = "events"

    def summary(self) -> dict:
        updates = max(self.rows - 1, 0)
        lat = np.asarray(self.latencies_s, dtype=np.float64) * 1000.0
        span = (self.last_row_wall - self.first_row_wall) if updates else 0.0
        compute = float(np.sum(self.compute_s)) if self.compute_s else 0.0
        return {
            "rows": self.rows,
            "updates": updates,
            "skipped": self.skipped,
            "skipped_fraction": round(self.skipped / (updates + self.skipped), 4) if updates + self.skipped else 0.0,
            "latency_p50_ms": round(float(np.percentile(lat, 50)), 2) if len(lat) else None,
            "latency_p99_ms": round(float(np.percentile(lat, 99)), 2) if len(lat) else None,
            "latency_max_ms": round(float(lat.max()), 2) if len(lat) else None,
            "fps": round(updates / span, 2) if span > 0 else None,
            "compute_fps": round(updates / compute, 2) if compute > 0 else None,
            # an update's wall time against its thread's CPU time: a wide gap means the
            # process waited for a core (a busy machine), not that the update is slow
            "update_wall_p99_ms": _p99_ms(self.compute_s),
            "update_cpu_p99_ms": _p99_ms(self.compute_cpu_s),
            "paused": self.paused,
            "template": self.template,
            "buffer_peak_events": self.buffer_peak_events,
            "t_first_us": self.t_first,
            "t_last_us": self.t_last,
            "wall_s": round(self.wall_s, 3),
            "every_us": self.step_us,
            "sensor": list(self.sensor),
            "stopped": self.stopped,
            "out": self.out,
        }


def run_live(source: EventSource, tracker, init_box, every_ms: float, out, *,
             json_lines: TextIO | None = None, duration_s: float | None = None) -> dict:
    """Track through ``source`` in real time, writing one ``x,y,w,h`` line per processed update to ``out``.

    The first line is the init box at ``t_first``. Each line is flushed as it is
    written; ``json_lines`` (e.g. ``sys.stdout``) gets ``{"t_us", "box", "confidence", "state",
    "latency_ms", "skipped"}`` per line too. Stops at the end of the stream, after
    ``duration_s`` wall-clock seconds, or on SIGINT / SIGTERM, and returns
    :meth:`LiveRun.summary`.
    """
    step_us = every_ms_step_us(every_ms)
    if duration_s is not None and not duration_s > 0:
        raise TrackingError(f"--duration-s must be positive, got {duration_s}")
    run = LiveRun(out=str(out), sensor=(source.width, source.height), step_us=step_us)
    buffer = EventBuffer(source.width, source.height)
    clock: UpdateClock | None = None
    done_k = due_k = -1
    due_at = init_due_at = 0.0
    t_seen = None
    ended_at = None
    started = time.monotonic()

    # a ChildReader is its own feed (its child process is the reader); any other source gets a thread
    feed_context = contextlib.nullcontext(source) if isinstance(source, ChildReader) else BatchFeed(source)
    with live_output(out) as handle, StopSignals() as signals, feed_context as feed:

        def write_row(t_us: int, box, due_wall: float, skipped: int) -> float:
            handle.write(box_line(box) + "\n")
            handle.flush()
            latency = time.monotonic() - due_wall
            if json_lines is not None:
                record = {"t_us": int(t_us), **box_json_fields(box),
                          "latency_ms": round(latency * 1000.0, 3), "skipped": skipped}
                json_lines.write(json.dumps(record) + "\n")
                json_lines.flush()
            run.rows += 1
            run.last_row_wall = time.monotonic()
            return latency

        while True:
            if signals.reason is not None:
                run.stopped = signals.reason
                break
            if duration_s is not None and time.monotonic() - started >= duration_s:
                run.stopped = "duration"
                break
            pending = due_k > done_k
            for item in feed.take(0.0 if pending or ended_at is not None else IDLE_WAIT_S):
                if item is EndOfStream:
                    ended_at = time.monotonic()
                    continue
                batch, arrival = item
                buffer.append(batch)
                if clock is None:
                    clock = UpdateClock(batch.t_first, step_us)
                    run.t_first = batch.t_first
                t_seen = batch.t_last
                k = clock.newest_complete(t_seen)
                if k > due_k:
                    due_k, due_at = k, arrival
                    if done_k < 0 and init_due_at == 0.0:
                        init_due_at = arrival
            if ended_at is not None and clock is not None:
                k = clock.last_within(t_seen)
                if k > due_k:
                    due_k, due_at = k, ended_at
                    if done_k < 0 and init_due_at == 0.0:
                        init_due_at = ended_at
            run.buffer_peak_events = max(run.buffer_peak_events, buffer.peak_events)
            if due_k > done_k and done_k < 0:
                t0 = clock.time(0)
                stream = buffer.stream()
                tracker.init(tracker.init_events(stream, t0), init_box, t0)
                box = tracker.box if hasattr(tracker, "box") else tuple(float(v) for v in init_box)
                write_row(t0, TrackedBox(box, 1.0, "tracked"), init_due_at, 0)  # as the file path's first row
                run.first_row_wall = run.last_row_wall
                done_k = 0
                trim_buffer(buffer, tracker, t0, step_us)
            elif due_k > done_k:
                k, skipped = due_k, due_k - done_k - 1
                t_prev, t_now = clock.time(done_k), clock.time(k)
                start, start_cpu = time.perf_counter(), time.thread_time()
                box = tracker.update(tracker.window(buffer.stream(), t_prev, t_now), t_now)
                run.compute_s.append(time.perf_counter() - start)
                run.compute_cpu_s.append(time.thread_time() - start_cpu)
                run.latencies_s.append(write_row(t_now, box, due_at, skipped))
                run.skipped += skipped
                done_k = k
                trim_buffer(buffer, tracker, t_now, step_us)
            elif ended_at is not None:
                run.stopped = "end of stream"
                break
        if clock is None:
            why = {"end of stream": "before the stream ended", "duration": f"within --duration-s {duration_s}",
                   "interrupted": "before the run was interrupted", "terminated": "before the run was terminated"}
            raise LiveStreamError(f"{source.name}: no event arrived {why[run.stopped]}; nothing was tracked")
        run.t_last = t_seen
        run.wall_s = time.monotonic() - started
    run.paused = int(getattr(tracker, "num_skipped", 0))
    run.template = getattr(tracker, "deferred_template", None) or "events"
    return run.summary()


def warm_up(tracker, updates: int = 3) -> None:
    """Run the calls a live run makes, on synthetic events, before the stream starts.

    The first calls pay one-off costs (numba compiling or loading its kernels for each array
    layout, torch's first allocations) that would otherwise land on the first live updates
    as latency, and make them skip. A live stream starts at its first event, so its init has
    no events and the template comes from the first window that shows the target: that path
    runs too, after one with a template at init. The real ``init`` afterwards resets the
    tracker's state.
    """
    rng = np.random.default_rng(0)
    size, count, step = 128, 6000, 20_000
    t = np.sort(rng.integers(0, step * (updates + 1), count))
    x, y = rng.integers(34, 94, count), rng.integers(34, 94, count)
    stream = EventStream.from_arrays(x, y, t, rng.integers(0, 2, count), size, size)
    box = (44.0, 44.0, 40.0, 40.0)
    for init_at in (step, stream.t_first):  # a template at init, then one deferred to the first window
        buffer = EventBuffer(size, size)
        buffer.append(stream.slice_time_right_closed(stream.t_first - 1, init_at))
        tracker.init(tracker.init_events(buffer.stream(), init_at), box, init_at)
        for k in range(1, updates + 1):
            t_prev, t_now = init_at + (k - 1) * step, init_at + k * step
            buffer.append(stream.slice_time_right_closed(t_prev, t_now))  # windows as run_live builds them
            tracker.update(tracker.window(buffer.stream(), t_prev, t_now), t_now)


#: where track_live reads the input: "process" (a child process, the default) or "thread"
READERS = ("process", "thread")


def track_live(spec: str, out, *, init_box, every_ms: float, tracker, json_lines: TextIO | None = None,
               duration_s: float | None = None, reader: str = "process") -> dict:
    """Open the live input ``spec`` (``dv://HOST:PORT`` or ``camera[:SERIAL]``) and :func:`run_live` on it.

    ``reader="process"`` reads it in a child process (:mod:`siamevent.live.child_reader`), so
    decoding packets never holds the GIL the tracker needs; ``"thread"`` reads it on a thread
    of this process, as :func:`run_live` does for a source object.
    """
    from siamevent.live.sources import open_source
    from siamevent.geometry import check_init_box

    if init_box is None:
        raise TrackingError(f"{spec}: a live stream has no ground truth; pass --init x,y,w,h")
    if every_ms is None:
        raise TrackingError(f"{spec}: pass --every-ms N (a live stream has no timestamps file)")
    every_ms_step_us(every_ms)
    if reader not in READERS:
        raise TrackingError(f"reader must be one of {list(READERS)}, got {reader!r}")
    prefer_workqueue_threads()
    warm_up(tracker)
    with (ChildReader(spec) if reader == "process" else open_source(spec)) as source:
        check_init_box(init_box, source.width, source.height)
        return run_live(source, tracker, init_box, every_ms, out, json_lines=json_lines, duration_s=duration_s)
