"""OpenCV CSRT / KCF run on images accumulated from events.

Each update renders the events of the last ``accumulation_us`` microseconds into a
grey image: 128 where nothing happened, brighter per ON event, darker per OFF event
(clipped at ``max_count`` events per pixel). A fixed accumulation time rather than
the GT interval keeps the image texture comparable between sequences whose GT rate
differs; the update still reports one box per GT timestamp.
"""

from __future__ import annotations

import numpy as np

from siamevent.baselines.opencv_trackers import OpenCVImageTracker, create_opencv_tracker
from siamevent.events import EventStream
from siamevent.tracking.base import EventTracker, TrackedBox


def render_event_frame(events: EventStream, max_count: int = 4) -> np.ndarray:
    """A BGR uint8 image (height, width, 3) of signed event counts around grey 128."""
    signed = np.zeros(events.height * events.width, dtype=np.int32)
    if len(events):
        flat = events.y.astype(np.int64) * events.width + events.x.astype(np.int64)
        signs = np.where(events.p == 1, 1, -1)
        np.add.at(signed, flat, signs)
    level = np.clip(signed, -max_count, max_count).reshape(events.height, events.width)
    grey = (128 + level * (127 // max_count)).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


class EventFrameTracker(EventTracker):
    """An OpenCV tracker fed with accumulated event frames."""

    input_kind = "events"

    def __init__(self, algorithm: str = "csrt", accumulation_us: int = 30_000, max_count: int = 4,
                 name: str | None = None):
        self.algorithm = algorithm
        self.accumulation_us = int(accumulation_us)
        self.max_count = int(max_count)
        self.name = name or algorithm
        self._core = OpenCVImageTracker(algorithm)
        create_opencv_tracker(algorithm)

    def window(self, stream: EventStream, t_prev: int, t_now: int) -> EventStream:
        return stream.slice_time_right_closed(t_now - self.accumulation_us, t_now)

    def init_events(self, stream: EventStream, t_us: int) -> EventStream:
        return stream.slice_time_right_closed(t_us - self.accumulation_us, t_us)

    def init(self, events: EventStream, box, t_us: int) -> None:
        self._core.init(render_event_frame(events, self.max_count), box)

    def update(self, events: EventStream, t_us: int) -> TrackedBox:
        return self._core.update(render_event_frame(events, self.max_count))
