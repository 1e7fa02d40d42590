"""The event container: a structured NumPy array plus the sensor size.

Conventions (see docs/conventions.md):

* fields ``x``, ``y`` are ``uint16`` pixel coordinates, 0-based, ``x < width``, ``y < height``;
* ``t`` is ``int64`` microseconds, non-decreasing;
* ``p`` is ``uint8`` polarity, **0 = OFF (brightness decrease), 1 = ON (increase)**.
  Readers convert ±1, bool and other encodings to 0/1 on input.

Sensor size is ``(width, height)``; tonic's ``(W, H, 2)`` appears only in the
tonic interop functions at the bottom of this module.
"""

from __future__ import annotations

import bisect
import os
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from siamevent.errors import EventValidationError

EVENT_DTYPE = np.dtype([("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "u1")])
MAX_COORDINATE = np.iinfo(np.uint16).max


def empty_events() -> np.ndarray:
    return np.zeros(0, dtype=EVENT_DTYPE)


def _as_int_array(values, name: str, source) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise EventValidationError(f"field '{name}' must be one-dimensional, got shape {arr.shape}", source)
    if arr.dtype.kind == "b":
        return arr.astype(np.int64)
    if arr.dtype.kind == "f":
        if arr.size and not np.all(np.isfinite(arr)):
            bad = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise EventValidationError(
                f"field '{name}' holds a non-finite value ({arr[bad]}) at event {bad}", source
            )
        rounded = np.rint(arr)
        # float64 -> int64 of a value past +-2**63 is undefined (numpy gives INT64_MIN):
        # a time of 1e30 s would silently become a huge negative number.
        too_large = np.abs(rounded) >= 2.0**63
        if arr.size and too_large.any():
            bad = int(np.flatnonzero(too_large)[0])
            raise EventValidationError(
                f"field '{name}' holds {arr[bad]:g} at event {bad}, beyond the int64 range "
                f"(|{name}| < 9.2e18{' us' if name == 't' else ''})", source
            )
        if arr.size and name != "t" and not np.array_equal(rounded, arr):
            bad = int(np.flatnonzero(rounded != arr)[0])
            raise EventValidationError(
                f"field '{name}' holds a non-integer value ({arr[bad]}) at event {bad}", source
            )
        return rounded.astype(np.int64)
    if arr.dtype.kind not in "iu":
        raise EventValidationError(f"field '{name}' must be numeric, got dtype {arr.dtype}", source)
    return arr.astype(np.int64, copy=False)


def normalize_polarity(p, source=None) -> np.ndarray:
    """Map any common polarity encoding (0/1, ±1, bool) to uint8 0/1."""
    arr = _as_int_array(p, "p", source)
    if arr.size == 0:
        return arr.astype(np.uint8)
    lo, hi = int(arr.min()), int(arr.max())
    if lo >= 0 and hi <= 1:
        return arr.astype(np.uint8)
    if lo >= -1 and hi <= 1 and not np.any(arr == 0):
        return (arr > 0).astype(np.uint8)
    raise EventValidationError(
        f"field 'p' must be 0/1 or -1/+1, found values in [{lo}, {hi}]", source
    )


@dataclass(frozen=True, eq=False)
class EventStream:
    """Events from one sensor, sorted by time.

    Construct with :meth:`from_arrays` (validates) or wrap an already valid
    structured array with ``EventStream(events, width, height)`` after calling
    :meth:`validate`.
    """

    events: np.ndarray
    width: int
    height: int

    # ----------------------------------------------------------------- build
    @classmethod
    def from_arrays(
        cls,
        x,
        y,
        t,
        p,
        width: int | None = None,
        height: int | None = None,
        *,
        sort: bool = False,
        source: str | os.PathLike | None = None,
    ) -> "EventStream":
        """Validate and pack field arrays. ``width``/``height`` default to max coordinate + 1.

        With ``sort=True`` unsorted timestamps are stably sorted with a warning;
        otherwise they raise :class:`EventValidationError`.
        """
        xs = _as_int_array(x, "x", source)
        ys = _as_int_array(y, "y", source)
        ts = _as_int_array(t, "t", source)
        ps = normalize_polarity(p, source)
        n = len(xs)
        if not (len(ys) == len(ts) == len(ps) == n):
            raise EventValidationError(
                f"fields have different lengths: x={n}, y={len(ys)}, t={len(ts)}, p={len(ps)}", source
            )
        for name, arr in (("x", xs), ("y", ys)):
            if n and arr.min() < 0:
                bad = int(np.argmin(arr))
                raise EventValidationError(
                    f"field '{name}' is negative ({arr[bad]}) at event {bad}", source
                )
            if n and arr.max() > MAX_COORDINATE:
                bad = int(np.argmax(arr))
                raise EventValidationError(
                    f"field '{name}' exceeds {MAX_COORDINATE} ({arr[bad]}) at event {bad}", source
                )
        if width is None:
            width = int(xs.max()) + 1 if n else 0
        if height is None:
            height = int(ys.max()) + 1 if n else 0
        events = np.empty(n, dtype=EVENT_DTYPE)
        events["x"], events["y"], events["t"], events["p"] = xs, ys, ts, ps
        stream = cls(events, int(width), int(height))
        if n > 1 and np.any(np.diff(ts) < 0):
            if not sort:
                bad = int(np.flatnonzero(np.diff(ts) < 0)[0]) + 1
                raise EventValidationError(
                    f"field 't' decreases at event {bad} ({ts[bad - 1]} -> {ts[bad]} us); "
                    "pass sort=True (CLI: --sort) to sort with a warning",
                    source,
                )
            warnings.warn(
                f"{source or 'events'}: timestamps were not sorted; sorted them (stable)",
                stacklevel=2,
            )
            stream = cls(events[np.argsort(ts, kind="stable")], int(width), int(height))
        stream.validate(source)
        return stream

    @classmethod
    def from_structured(
        cls, events: np.ndarray, width: int | None = None, height: int | None = None, **kw
    ) -> "EventStream":
        names = events.dtype.names or ()
        missing = [f for f in ("x", "y", "t", "p") if f not in names]
        if missing:
            raise EventValidationError(f"structured array lacks field(s) {missing}", kw.get("source"))
        return cls.from_arrays(events["x"], events["y"], events["t"], events["p"], width, height, **kw)

    @classmethod
    def empty(cls, width: int, height: int) -> "EventStream":
        return cls(empty_events(), int(width), int(height))

    def validate(self, source: str | os.PathLike | None = None) -> "EventStream":
        ev = self.events
        if ev.dtype != EVENT_DTYPE:
            raise EventValidationError(f"dtype must be {EVENT_DTYPE}, got {ev.dtype}", source)
        if self.width <= 0 or self.height <= 0:
            if len(ev):
                raise EventValidationError(
                    f"sensor size must be positive, got {self.width}x{self.height}", source
                )
        if len(ev):
            if int(ev["x"].max()) >= self.width:
                bad = int(np.argmax(ev["x"]))
                raise EventValidationError(
                    f"field 'x' = {ev['x'][bad]} at event {bad} lies outside the sensor width {self.width}",
                    source,
                )
            if int(ev["y"].max()) >= self.height:
                bad = int(np.argmax(ev["y"]))
                raise EventValidationError(
                    f"field 'y' = {ev['y'][bad]} at event {bad} lies outside the sensor height {self.height}",
                    source,
                )
            if len(ev) > 1 and np.any(np.diff(ev["t"]) < 0):
                bad = int(np.flatnonzero(np.diff(ev["t"]) < 0)[0]) + 1
                raise EventValidationError(f"field 't' decreases at event {bad}", source)
            if int(ev["p"].max()) > 1:
                raise EventValidationError("field 'p' must be 0 or 1", source)
        return self

    # ------------------------------------------------------------ properties
    def __len__(self) -> int:
        return len(self.events)

    @property
    def x(self) -> np.ndarray:
        return self.events["x"]

    @property
    def y(self) -> np.ndarray:
        return self.events["y"]

    @property
    def t(self) -> np.ndarray:
        return self.events["t"]

    @property
    def p(self) -> np.ndarray:
        return self.events["p"]

    @property
    def sensor_size(self) -> tuple[int, int]:
        return (self.width, self.height)

    @property
    def t_first(self) -> int | None:
        return int(self.events["t"][0]) if len(self.events) else None

    @property
    def t_last(self) -> int | None:
        return int(self.events["t"][-1]) if len(self.events) else None

    def _with(self, events: np.ndarray) -> "EventStream":
        return EventStream(events, self.width, self.height)

    # ------------------------------------------------------------ operations
    def search_time(self, t_us: int, side: str = "left") -> int:
        """``np.searchsorted(self.t, t_us, side)`` without its copy of the time column.

        ``self.t`` is a strided view into the structured array, and numpy's
        searchsorted copies a non-contiguous array first: 86 ms on a 13 M-event
        stream, against microseconds for this bisection, once per tracker update.
        """
        find = bisect.bisect_left if side == "left" else bisect.bisect_right
        return find(self.events["t"], int(t_us))

    def index_range(self, t0: int, t1: int) -> tuple[int, int]:
        """Indices [i0, i1) of events with t0 <= t < t1, by binary search."""
        return self.search_time(t0, "left"), self.search_time(t1, "left")

    def slice_time(self, t0: int, t1: int) -> "EventStream":
        """Events with ``t0 <= t < t1`` (a view, no copy)."""
        i0, i1 = self.index_range(t0, t1)
        return self._with(self.events[i0:i1])

    def slice_time_right_closed(self, t0: int, t1: int) -> "EventStream":
        """Events with ``t0 < t <= t1``: the tracker's update window (t_{k-1}, t_k]."""
        return self._with(self.events[self.search_time(t0, "right"):self.search_time(t1, "right")])

    def crop(self, x0: int, y0: int, x1: int, y1: int, *, shift: bool = False) -> "EventStream":
        """Events with ``x0 <= x < x1`` and ``y0 <= y < y1``.

        With ``shift=True`` coordinates become relative to (x0, y0) and the
        sensor size becomes the ROI size; bounds are clipped to the sensor.
        """
        x0, y0 = max(int(x0), 0), max(int(y0), 0)
        x1, y1 = min(int(x1), self.width), min(int(y1), self.height)
        if x1 <= x0 or y1 <= y0:
            return EventStream(empty_events(), max(x1 - x0, 0) if shift else self.width,
                               max(y1 - y0, 0) if shift else self.height)
        ev = self.events
        keep = (ev["x"] >= x0) & (ev["x"] < x1) & (ev["y"] >= y0) & (ev["y"] < y1)
        out = ev[keep]
        if not shift:
            return self._with(out)
        out = out.copy()
        out["x"] -= x0
        out["y"] -= y0
        return EventStream(out, x1 - x0, y1 - y0)

    @staticmethod
    def concatenate(streams: Iterable["EventStream"], *, sort: bool = False) -> "EventStream":
        """Join streams of the same sensor. Overlapping time ranges need ``sort=True``."""
        streams = list(streams)
        if not streams:
            raise EventValidationError("concatenate needs at least one stream")
        sizes = {s.sensor_size for s in streams}
        if len(sizes) != 1:
            raise EventValidationError(f"cannot concatenate streams of different sensor sizes {sorted(sizes)}")
        width, height = sizes.pop()
        events = np.concatenate([s.events for s in streams])
        if len(events) > 1 and np.any(np.diff(events["t"]) < 0):
            if not sort:
                raise EventValidationError(
                    "concatenated streams overlap in time; pass sort=True to merge them"
                )
            events = events[np.argsort(events["t"], kind="stable")]
        return EventStream(events, width, height)

    def iter_windows_by_duration(
        self, duration_us: int, *, t_start: int | None = None, t_end: int | None = None
    ) -> Iterator["EventStream"]:
        """Consecutive windows [t_start + k*d, t_start + (k+1)*d) covering the stream."""
        if duration_us <= 0:
            raise EventValidationError(f"window duration must be positive, got {duration_us} us")
        if not len(self.events) and (t_start is None or t_end is None):
            return
        t_start = self.t_first if t_start is None else int(t_start)
        t_end = self.t_last + 1 if t_end is None else int(t_end)
        edges = np.arange(t_start, t_end + duration_us, duration_us, dtype=np.int64)
        edges = edges[edges <= t_end + duration_us - 1]
        idx = np.searchsorted(self.events["t"], edges, "left")
        for k in range(len(edges) - 1):
            if edges[k] >= t_end:
                break
            yield self._with(self.events[idx[k]:idx[k + 1]])

    def iter_windows_by_count(self, count: int) -> Iterator["EventStream"]:
        """Consecutive windows of ``count`` events (the last may be shorter)."""
        if count <= 0:
            raise EventValidationError(f"window event count must be positive, got {count}")
        for i in range(0, len(self.events), count):
            yield self._with(self.events[i:i + count])

    def summary(self) -> dict:
        """The figures ``siamevent info`` prints (sums as Python ints to avoid overflow)."""
        n = len(self.events)
        t_first, t_last = self.t_first, self.t_last
        duration = (t_last - t_first) if n else 0
        return {
            "num_events": n,
            "width": self.width,
            "height": self.height,
            "t_first_us": t_first,
            "t_last_us": t_last,
            "duration_us": duration,
            "num_positive": int(np.count_nonzero(self.events["p"])),
            "sum_x": int(self.events["x"].sum(dtype=np.int64)),
            "sum_y": int(self.events["y"].sum(dtype=np.int64)),
            "event_rate_hz": (n / (duration * 1e-6)) if duration > 0 else None,
        }


# ------------------------------------------------------------------ tonic
TONIC_DTYPE = np.dtype([("x", "<i2"), ("y", "<i2"), ("t", "<i8"), ("p", "?")])


def to_tonic(stream: EventStream) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Return tonic's ``events_struct`` array (p as bool) and its ``(W, H, 2)`` sensor size."""
    out = np.empty(len(stream), dtype=TONIC_DTYPE)
    out["x"], out["y"], out["t"] = stream.x, stream.y, stream.t
    out["p"] = stream.p.astype(bool)
    return out, (stream.width, stream.height, 2)


def from_tonic(events: np.ndarray, sensor_size: tuple[int, ...], *, sort: bool = False) -> EventStream:
    """Build a stream from a tonic structured array and a ``(W, H, 2)`` sensor size."""
    if len(sensor_size) < 2:
        raise EventValidationError(f"tonic sensor_size must be (W, H, 2), got {sensor_size}")
    return EventStream.from_structured(events, int(sensor_size[0]), int(sensor_size[1]), sort=sort)
