"""Timing the SiamEvent tracker stage by stage, for the paper's speed analysis.

``experiments/speed.py`` and ``benchmarks/bench_tracking.py`` both measure with
these helpers, so the two report the same quantities:

* :func:`timed_updates` - the full pipeline, events -> box (windowing, edge
  detector, embedding, network, response post-processing);
* :func:`record_search_tensors` + :func:`timed_calls` - replay the updates from
  already-embedded search tensors (the paper's "events already embedded");
* :func:`simulate_and_track` - video frames -> (flow upsampling, ESIM) -> events
  -> box, one update per original frame (the paper's "event simulation and
  tracking run together").

Every timing keeps wall and process-CPU seconds per update; the first
``WARMUP_UPDATES`` updates are run but not timed (lazy allocations, numba).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from siamevent.events import EventStream

WARMUP_UPDATES = 3


@dataclass(frozen=True)
class Timing:
    """Wall and CPU seconds of each timed update."""

    wall_s: np.ndarray
    cpu_s: np.ndarray

    @property
    def fps(self) -> float:
        return len(self.wall_s) / float(self.wall_s.sum()) if len(self.wall_s) else float("nan")

    @property
    def median_ms(self) -> float:
        return 1000.0 * float(np.median(self.wall_s))

    @property
    def cpu_ms(self) -> float:
        return 1000.0 * float(self.cpu_s.mean())

    def row(self, label: str, extra: str = "") -> str:
        return (f"  {label:<34} {self.fps:7.1f} fps  med {self.median_ms:7.2f} ms  "
                f"cpu {self.cpu_ms:7.2f} ms/update {extra}").rstrip()


class _Stopwatch:
    """``start()`` / ``stop()`` laps (or ``with watch:``); laps before WARMUP_UPDATES are dropped."""

    def __init__(self):
        self.wall, self.cpu = [], []
        self.laps = 0

    def start(self) -> None:
        self._w, self._c = time.perf_counter(), time.process_time()

    def stop(self) -> None:
        if self.laps >= WARMUP_UPDATES:
            self.wall.append(time.perf_counter() - self._w)
            self.cpu.append(time.process_time() - self._c)
        self.laps += 1

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()
        return False

    def timing(self) -> Timing:
        return Timing(np.array(self.wall), np.array(self.cpu))


def timed_updates(tracker, stream: EventStream, box, timestamps_us: Sequence[int]) -> Timing:
    """Init on ``box`` at ``timestamps_us[0]``, then time one pipeline update per later timestamp."""
    tracker.init(tracker.init_events(stream, int(timestamps_us[0])), box, int(timestamps_us[0]))
    watch = _Stopwatch()
    for t_prev, t_now in zip(timestamps_us[:-1], timestamps_us[1:]):
        with watch:
            tracker.update(tracker.window(stream, int(t_prev), int(t_now)), int(t_now))
    return watch.timing()


def record_search_tensors(tracker) -> list[tuple]:
    """Make ``tracker`` keep each update's ``(search tensors, centre, size, search size, sensor)``.

    The list fills as the tracker updates; replay it through
    ``tracker.locator.locate`` to time the updates without embedding.
    """
    calls: list[tuple] = []
    original = tracker.search_tensors

    def recording(events, search_size, t0, t1):
        tensors = original(events, search_size, t0, t1)
        calls.append((tensors, tracker._center, tracker._size, search_size, tracker._sensor))
        return tensors

    tracker.search_tensors = recording
    return calls


def timed_calls(function: Callable, calls: Iterable[tuple]) -> Timing:
    """Time ``function(*args)`` for each ``args`` of ``calls``."""
    watch = _Stopwatch()
    for args in calls:
        with watch:
            function(*args)
    return watch.timing()


def simulate_and_track(tracker, frames: Iterable[np.ndarray], timestamps_us: Sequence[int], box, *,
                       upsample_fps: float | None, simulator_config=None) -> Timing:
    """Time, per original frame, upsampling to it, simulating its events and one tracker update.

    ``frames`` are BGR or grayscale images at ``timestamps_us``; ``upsample_fps``
    None feeds them to ESIM as they are. ``tracker`` is a SiamEventTracker; its
    template comes from the events of the first interval, on ``box``, at the
    second frame.
    """
    from siamevent.simulator.config import SimulatorConfig
    from siamevent.simulator.esim import EventSimulator, to_grayscale
    from siamevent.simulator.upsample import upsample_frames

    frames = iter(frames)
    first = next(frames)
    height, width = first.shape[:2]
    simulator = EventSimulator(width, height, simulator_config or SimulatorConfig())

    def all_frames():
        yield first
        yield from frames

    if upsample_fps:
        stream = upsample_frames(all_frames(), timestamps_us, upsample_fps)
    else:
        stream = ((frame, int(t), True) for frame, t in zip(all_frames(), timestamps_us))
    watch = _Stopwatch()
    pending: list[EventStream] = []
    t_prev, initialised = None, False
    for frame, t_us, is_original in stream:
        pending.append(simulator.feed(to_grayscale(frame), int(t_us)))
        if not is_original:
            continue
        events = EventStream.concatenate(pending) if len(pending) > 1 else pending[0]
        pending = []
        if t_prev is not None and not initialised:
            tracker.init(events, box, int(t_us), time_window=(t_prev, int(t_us)))
            initialised = True
        elif initialised:
            tracker.update(events, int(t_us))
            watch.stop()  # the lap spans this frame's upsampling, simulation and update
        t_prev = int(t_us)
        watch.start()
    return watch.timing()
