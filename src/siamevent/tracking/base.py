"""The one ``Tracker`` interface every tracker shares (SiamEvent and all baselines).

Evaluation only calls :meth:`Tracker.track_sequence`. Event trackers implement
``init`` / ``update`` / ``track`` (siamfc-pytorch style) and inherit a
``track_sequence`` built on them; frame trackers implement ``init_frame`` /
``update_frame`` on images and inherit theirs.
"""

from __future__ import annotations

import itertools
import time
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from siamevent.errors import TrackingError
from siamevent.events import EventStream

#: what a tracker says of each box: on the target, unsure, or no longer on it
STATES = ("tracked", "uncertain", "lost")


class TrackedBox(tuple):
    """A box ``(x, y, w, h)`` with the tracker's ``confidence`` in it and its ``state``.

    It unpacks and compares as the four floats, so code written for plain boxes keeps
    working. ``confidence`` lies in [0, 1] (NaN where a tracker has no such measure);
    ``state`` is one of :data:`STATES`.
    """

    confidence: float
    state: str

    def __new__(cls, box, confidence: float = float("nan"), state: str = "tracked"):
        self = super().__new__(cls, (float(v) for v in box))
        if len(self) != 4:
            raise TrackingError(f"a box has 4 values (x, y, w, h), got {len(self)}")
        if state not in STATES:
            raise TrackingError(f"unknown tracking state {state!r}; expected one of {', '.join(STATES)}")
        self.confidence = float(confidence)
        self.state = state
        return self

    def __reduce__(self):
        return TrackedBox, (tuple(self), self.confidence, self.state)

    def __repr__(self) -> str:
        return f"TrackedBox({tuple(self)!r}, confidence={self.confidence:.3f}, state={self.state!r})"


def as_tracked_box(box) -> TrackedBox:
    """``box`` itself when it already carries a confidence, else the box with none (NaN, tracked)."""
    return box if isinstance(box, TrackedBox) else TrackedBox(box)


def box_json_fields(box) -> dict:
    """``{"box", "confidence", "state"}`` of one box as JSON rows carry them (``--json-lines``):
    the box to 2 decimals, the confidence to 4 (null where the tracker has none)."""
    box = as_tracked_box(box)
    confidence = round(box.confidence, 4) if np.isfinite(box.confidence) else None
    return {"box": [round(float(v), 2) for v in box], "confidence": confidence, "state": box.state}


@dataclass
class TrackResult:
    """Boxes per requested timestamp, the compute time each took (seconds), and the
    tracker's confidence and state per box (NaN and "tracked" where it has none)."""

    boxes: np.ndarray  # (N, 4) x, y, w, h
    timestamps_us: np.ndarray  # (N,)
    compute_s: np.ndarray  # (N,) wall time of each init/update call
    info: dict = field(default_factory=dict)
    confidence: np.ndarray | None = None  # (N,) in [0, 1] or NaN
    states: np.ndarray | None = None  # (N,) one of STATES

    def __post_init__(self):
        n = len(self.boxes)
        if self.confidence is None:
            self.confidence = np.full(n, np.nan)
        if self.states is None:
            self.states = np.full(n, "tracked", dtype=object)

    @classmethod
    def from_rows(cls, rows, **info) -> "TrackResult":
        """Pack ``EventTracker.track``'s ``(t_us, box, compute_s)`` rows."""
        rows = list(rows)
        boxes = [as_tracked_box(r[1]) for r in rows]
        return cls(
            boxes=np.array([tuple(b) for b in boxes], dtype=np.float64).reshape(-1, 4),
            timestamps_us=np.array([r[0] for r in rows], dtype=np.int64),
            compute_s=np.array([r[2] for r in rows], dtype=np.float64),
            info=info,
            confidence=np.array([b.confidence for b in boxes], dtype=np.float64),
            states=np.array([b.state for b in boxes], dtype=object),
        )

    @property
    def fps(self) -> float:
        total = float(self.compute_s[1:].sum()) if len(self.compute_s) > 1 else 0.0
        return (len(self.compute_s) - 1) / total if total > 0 else float("inf")


def check_timestamps(timestamps) -> np.ndarray:
    ts = np.asarray(timestamps, dtype=np.int64)
    if ts.ndim != 1 or len(ts) == 0:
        raise TrackingError("timestamps must be a non-empty 1-D list of microseconds")
    if len(ts) > 1 and np.any(np.diff(ts) <= 0):
        bad = int(np.flatnonzero(np.diff(ts) <= 0)[0]) + 1
        raise TrackingError(
            f"timestamps must increase strictly: row {bad} ({ts[bad]} us) does not follow "
            f"row {bad - 1} ({ts[bad - 1]} us)"
        )
    return ts


class Tracker(ABC):
    """Base of every tracker. ``name`` is the key used in results and on the CLI."""

    name: str = "tracker"
    #: what the tracker reads from a sequence: "events", "frames" or "blur_N"
    input_kind: str = "events"

    @abstractmethod
    def track_sequence(self, sequence, init_box=None, timestamps_us=None) -> TrackResult:
        """Track through a :class:`~siamevent.data.sequence.Sequence`.

        Defaults: the first GT row as init box and the sequence's GT timestamps.
        The first returned box is the init box.
        """


class EventTracker(Tracker):
    """A tracker fed by event windows: ``init(events, box, t)`` then ``update(events)``."""

    input_kind = "events"

    @abstractmethod
    def init(self, events: EventStream, box, t_us: int) -> None:
        """Start on ``box`` at time ``t_us``; ``events`` are those before ``t_us``."""

    @abstractmethod
    def update(self, events: EventStream, t_us: int) -> tuple[float, float, float, float]:
        """Return the box at ``t_us`` given the events of the window ending at ``t_us``
        (a :class:`TrackedBox` where the tracker measures its confidence)."""

    def window(self, stream: EventStream, t_prev: int, t_now: int) -> EventStream:
        """Events of one update: (t_prev, t_now] unless a subclass configures otherwise."""
        return stream.slice_time_right_closed(t_prev, t_now)

    def init_events(self, stream: EventStream, t_us: int) -> EventStream:
        """Events used to build the template: everything up to and including ``t_us``."""
        return stream.slice_time_right_closed(np.iinfo(np.int64).min, t_us)

    def init_sequence(self, sequence, stream: EventStream, box, t_us: int) -> str:
        """Start on ``box`` at time ``t_us`` of ``sequence`` (whose events are ``stream``).

        Returns what built the template. The offline runs and the streaming
        evaluation both start here, so a tracker starts the same way in both.
        """
        self.init(self.init_events(stream, t_us), box, t_us)
        return "events"

    def track(self, stream: EventStream, init_box, timestamps_us: Iterable[int]) -> Iterator[tuple]:
        """Yield ``(t_us, box, compute_s)`` per timestamp, each box a :class:`TrackedBox`;
        the first is the init box (confidence 1, tracked)."""
        ts = check_timestamps(list(timestamps_us))
        start = time.perf_counter()
        self.init(self.init_events(stream, int(ts[0])), init_box, int(ts[0]))
        yield int(ts[0]), TrackedBox(init_box, 1.0, "tracked"), time.perf_counter() - start
        yield from self.follow(stream, ts)

    def follow(self, stream: EventStream, ts) -> Iterator[tuple]:
        """Yield ``(t_us, box, compute_s)`` for ``ts[1:]``, the tracker initialised at ``ts[0]``."""
        for t_prev, t_now in zip(ts[:-1], ts[1:]):
            start = time.perf_counter()
            box = as_tracked_box(self.update(self.window(stream, int(t_prev), int(t_now)), int(t_now)))
            yield int(t_now), box, time.perf_counter() - start

    def track_sequence(self, sequence, init_box=None, timestamps_us=None) -> TrackResult:
        ts = sequence.timestamps_us if timestamps_us is None else check_timestamps(timestamps_us)
        box = sequence.init_box if init_box is None else init_box
        stream = sequence.events()
        start = time.perf_counter()
        self.init_sequence(sequence, stream, box, int(ts[0]))
        first = (int(ts[0]), TrackedBox(box, 1.0, "tracked"), time.perf_counter() - start)
        return TrackResult.from_rows(itertools.chain([first], self.follow(stream, ts)))


class FrameTracker(Tracker):
    """A tracker fed by images aligned with GT rows (clean frames or N-merged blur)."""

    input_kind = "frames"

    @abstractmethod
    def init_frame(self, image: np.ndarray, box) -> None: ...

    @abstractmethod
    def update_frame(self, image: np.ndarray) -> tuple[float, float, float, float]: ...

    def track_sequence(self, sequence, init_box=None, timestamps_us=None) -> TrackResult:
        first_row = self._first_row(sequence, timestamps_us)
        images = itertools.islice(sequence.frame_images(self.input_kind), first_row, None)
        box = (sequence.init_box if first_row == 0 else sequence.groundtruth[first_row]) if init_box is None else init_box
        boxes, compute = [], []
        for k, image in enumerate(images):
            start = time.perf_counter()
            if k == 0:
                self.init_frame(image, box)
                out = TrackedBox(box, 1.0, "tracked")
            else:
                out = as_tracked_box(self.update_frame(image))
            compute.append(time.perf_counter() - start)
            boxes.append(out)
        return TrackResult.from_rows(zip(sequence.timestamps_us[first_row: first_row + len(boxes)], boxes, compute))

    def _first_row(self, sequence, timestamps_us) -> int:
        """The GT row to start from: timestamps must be the GT times from some row to the last
        (a temporal-robustness segment), since a frame tracker reads one frame per GT row."""
        if timestamps_us is None:
            return 0
        ts, gt_ts = check_timestamps(timestamps_us), sequence.timestamps_us
        first_row = len(gt_ts) - len(ts)
        if first_row < 0 or not np.array_equal(gt_ts[first_row:], ts):
            raise TrackingError(
                f"{self.name} reads one frame per GT row; timestamps must be the sequence's GT times "
                "from one row to its last"
            )
        return first_row
