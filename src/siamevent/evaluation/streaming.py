"""Streaming, latency-aware evaluation in the spirit of STARE (ESOT500, Zhang et al. 2024).

Offline evaluation gives the tracker every GT timestamp and waits for it. Here the
tracker's real compute time advances the stream clock instead:

* after ``init`` at ``t_0`` the clock reads ``t_0 + c_init``;
* an **event tracker** then updates on the events between its previous update
  time and the current clock, to the time ``t`` = clock; its box becomes available
  at ``t + c`` (``c`` its measured compute time), and the next update starts there.
  Updates are at least ``min_step_us`` apart: a tracker faster than that waits for
  events instead of spinning on empty windows;
* a **frame tracker** takes the newest frame that has arrived by the clock (waiting
  for the next one if it has seen them all), skipping the frames it was too slow for;
* the box reported at each GT time is the last one *available* at that time (the
  init box before the first update finishes).

``speed_factor`` multiplies measured compute times (2.0 = a machine half as fast).
Compute is measured on whatever machine runs the evaluation; on a shared CPU the
figures are noisy, so compare trackers from the same run.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from siamevent.errors import ConfigError, TrackingError
from siamevent.tracking.base import EventTracker, FrameTracker, TrackResult


@dataclass(frozen=True)
class StreamingOptions:
    speed_factor: float = 1.0
    min_step_us: int = 1000

    def __post_init__(self):
        # a zero, negative or NaN factor would run the stream clock backwards or not at all
        if not (isinstance(self.speed_factor, (int, float)) and math.isfinite(self.speed_factor)
                and self.speed_factor > 0):
            raise ConfigError(f"the streaming speed factor (--speed-factor) must be a positive finite number, "
                              f"got {self.speed_factor!r}")
        if isinstance(self.min_step_us, bool) or not isinstance(self.min_step_us, int) or self.min_step_us < 1:
            raise ConfigError(f"StreamingOptions.min_step_us must be a positive integer, got {self.min_step_us!r}")


def boxes_at_times(available_us: np.ndarray, boxes: np.ndarray, query_us: np.ndarray) -> np.ndarray:
    """For each query time, the last box whose availability time is <= it (the first box if none)."""
    index = np.searchsorted(available_us, query_us, side="right") - 1
    return boxes[np.clip(index, 0, len(boxes) - 1)]


def _elapsed_us(start: float, speed_factor: float) -> int:
    return int(round((time.perf_counter() - start) * 1e6 * speed_factor))


def _stream_events(tracker: EventTracker, sequence, options: StreamingOptions):
    ts = sequence.timestamps_us
    stream = sequence.events()
    init_box = tuple(float(v) for v in sequence.init_box)
    start = time.perf_counter()
    tracker.init_sequence(sequence, stream, init_box, int(ts[0]))
    clock = int(ts[0]) + _elapsed_us(start, options.speed_factor)
    available, boxes, compute = [int(ts[0])], [init_box], []
    t_prev, t_end = int(ts[0]), int(ts[-1])
    while True:
        t_now = max(clock, t_prev + options.min_step_us)
        if t_now > t_end:
            break
        start = time.perf_counter()
        box = tracker.update(tracker.window(stream, t_prev, t_now), t_now)
        cost = _elapsed_us(start, options.speed_factor)
        clock = t_now + cost
        available.append(clock)
        boxes.append(tuple(float(v) for v in box))
        compute.append(cost / 1e6)
        t_prev = t_now
    return np.array(available, dtype=np.int64), np.array(boxes, dtype=np.float64), compute


def _stream_frames(tracker: FrameTracker, sequence, options: StreamingOptions):
    import cv2

    ts = sequence.timestamps_us
    paths = sequence.frame_paths(tracker.input_kind)
    init_box = tuple(float(v) for v in sequence.init_box)

    def read(k):
        image = cv2.imread(str(paths[k]), cv2.IMREAD_COLOR)
        if image is None:
            raise TrackingError(f"{paths[k]}: unreadable image")
        return image

    first = read(0)
    start = time.perf_counter()
    tracker.init_frame(first, init_box)
    clock = int(ts[0]) + _elapsed_us(start, options.speed_factor)
    available, boxes, compute = [int(ts[0])], [init_box], []
    last_seen = 0
    while True:
        newest = int(np.searchsorted(ts, clock, side="right")) - 1
        if newest <= last_seen:
            newest = last_seen + 1
            if newest >= len(ts):
                break
            clock = int(ts[newest])
        image = read(newest)
        start = time.perf_counter()
        box = tracker.update_frame(image)
        cost = _elapsed_us(start, options.speed_factor)
        clock += cost
        available.append(clock)
        boxes.append(tuple(float(v) for v in box))
        compute.append(cost / 1e6)
        last_seen = newest
    return np.array(available, dtype=np.int64), np.array(boxes, dtype=np.float64), compute


def stream_track(tracker, sequence, options: StreamingOptions | None = None) -> TrackResult:
    """Run ``tracker`` on ``sequence`` under the streaming clock; one box per GT row.

    ``compute_s`` holds the per-update compute times (not per GT row: a slow tracker
    makes fewer updates than there are rows); ``info`` holds the update count and
    the availability times.
    """
    options = options or StreamingOptions()
    if isinstance(tracker, EventTracker):
        available, boxes, compute = _stream_events(tracker, sequence, options)
    elif isinstance(tracker, FrameTracker):
        available, boxes, compute = _stream_frames(tracker, sequence, options)
    else:
        raise TrackingError(
            f"{tracker.name}: streaming evaluation needs an EventTracker or a FrameTracker, "
            f"got {type(tracker).__name__}"
        )
    ts = sequence.timestamps_us
    reported = boxes_at_times(available, boxes, ts)
    return TrackResult(
        boxes=reported,
        timestamps_us=ts.copy(),
        compute_s=np.array(compute, dtype=np.float64),
        info={"num_updates": len(compute), "available_us": available.tolist()},
    )
