"""Event files read window by window, so tracking a span of a file never loads the whole file.

:func:`open_event_source` returns an object that answers the questions trackers and the
renderer ask of an :class:`~siamevent.events.container.EventStream` -
``slice_time_right_closed(t0, t1)``, ``slice_time(t0, t1)``, ``search_time(t, side)``,
``events[i0:i1]``, ``width`` / ``height``, ``t_first`` / ``t_last`` - by reading only
the events each answer needs:

* :class:`HDF5EventSource` (``.h5`` / ``.hdf5``, sequence directories): random access
  through ``ms_to_idx`` and a binary search, the file held open;
* :class:`ChunkedEventSource` (every other format): a forward-only window over
  :func:`~siamevent.events.io.iter_event_chunks`, keeping only the events from the
  start of the latest request on (``history_us`` before it, for windows that reach back).
  Trackers ask for windows in time order, so nothing is read twice; a request before what
  was kept raises ``TrackingError``.

Every window is an ordinary ``EventStream`` holding exactly the events, in the same
order, that the same request on ``read_events(path)`` returns, so a tracker gives the
same boxes either way.

A window that may be long (boxes seconds apart) can be asked for by its tail instead:
``slice_time_tail(t0, t1, deciding_start)`` reads ``(t0, t1]`` from its end, or forward
keeping a bounded tail, and stops once ``deciding_start`` says the latest events decide
what the caller computes (the tracker's density cap and edge detector look only at the
latest events), so memory follows the tail, not the gap between two boxes.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from siamevent.errors import TrackingError
from siamevent.events.container import EVENT_DTYPE, EventStream

#: events per chunk for formats read forward (about 14 MB per decoded chunk)
STREAM_CHUNK_EVENTS = 1_000_000
#: events of a window's tail read before asking whether they decide it (about 13 MB)
TAIL_BLOCK_EVENTS = 1_000_000


class _IndexedEvents:
    """``source.events[i0:i1]``: the events with global indices i0..i1-1, read on demand."""

    def __init__(self, source):
        self._source = source

    def __len__(self) -> int:
        return len(self._source)

    def __getitem__(self, key) -> np.ndarray:
        if not isinstance(key, slice) or key.step not in (None, 1):
            raise TrackingError("a streamed event source is read by contiguous index ranges only")
        start, stop, _ = key.indices(len(self._source)) if self._source.length_known else (key.start, key.stop, 1)
        return self._source.read_indices(int(start or 0), int(stop))


class _EventSource:
    width: int
    height: int
    length_known = True

    @property
    def sensor_size(self) -> tuple[int, int]:
        return (self.width, self.height)

    @property
    def events(self) -> _IndexedEvents:
        return _IndexedEvents(self)

    def _stream(self, events: np.ndarray) -> EventStream:
        return EventStream(events, self.width, self.height)

    def slice_time(self, t0: int, t1: int) -> EventStream:
        """Events with ``t0 <= t < t1``."""
        return self._stream(self.read_indices(self.search_time(t0, "left"), self.search_time(t1, "left")))

    def slice_time_right_closed(self, t0: int, t1: int) -> EventStream:
        """Events with ``t0 < t <= t1``: the tracker's update window."""
        return self._stream(self.read_indices(self.search_time(t0, "right"), self.search_time(t1, "right")))

    def slice_time_tail(self, t0: int, t1: int, deciding_start) -> tuple[EventStream, int]:
        """The latest events of ``(t0, t1]`` that decide what the caller computes, and a time ``t_from``
        such that they hold every event of the window with ``t > t_from`` (``t0`` when whole).

        ``deciding_start(x, y)`` takes the coordinates of a time-ordered suffix of the window and
        returns the index from which on they decide (None: an earlier event may matter). Blocks
        of :data:`TAIL_BLOCK_EVENTS` are read from the end, doubling, until it decides or the window
        is whole.
        """
        lo, hi = self.search_time(t0, "right"), self.search_time(t1, "right")
        block = TAIL_BLOCK_EVENTS
        while True:
            start = max(lo, hi - block)
            events = self.read_indices(start, hi)
            cut = deciding_start(events["x"], events["y"]) if start > lo else None
            if cut is not None:
                return self._stream(events[cut:]), int(events["t"][cut])
            if start == lo:
                return self._stream(events), int(t0)
            block *= 2


class HDF5EventSource(_EventSource):
    """Windows of an HDF5 event file (ours or DSEC), read through its ``ms_to_idx`` index."""

    def __init__(self, path, *, width=None, height=None):
        from siamevent.events.hdf5 import open_layout

        self.path = Path(os.fspath(path))
        self._context = open_layout(self.path, width, height)
        self._layout = self._context.__enter__()
        self.width, self.height = int(self._layout.width), int(self._layout.height)

    def close(self) -> None:
        if self._context is not None:
            self._context.__exit__(None, None, None)
            self._context = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: the file closes with the process
            pass

    def __len__(self) -> int:
        return int(self._layout.count)

    def search_time(self, t_us: int, side: str = "left") -> int:
        t_us = int(t_us)
        if side == "right":
            if t_us == np.iinfo(np.int64).max:
                return len(self)
            t_us += 1  # first index with t > t_us is the first with t >= t_us + 1 (integer times)
        elif t_us == np.iinfo(np.int64).min:
            return 0
        if self._layout.ms_to_idx is None or not len(self._layout.ms_to_idx):
            return self._bisect(t_us)
        return self._layout.index_range(t_us, t_us)[0]

    def _bisect(self, t_us: int) -> int:
        """First index with t >= t_us, reading one time per step: a file without ms_to_idx
        would otherwise have its whole time column read for every window."""
        times, offset = self._layout.datasets["t"], self._layout.t_offset
        lo, hi = 0, len(self)
        while lo < hi:
            mid = (lo + hi) // 2
            if int(times[mid]) + offset < t_us:
                lo = mid + 1
            else:
                hi = mid
        return lo

    def read_indices(self, start: int, stop: int) -> np.ndarray:
        start, stop = max(int(start), 0), min(int(stop), len(self))
        if stop <= start:
            return np.zeros(0, EVENT_DTYPE)
        from siamevent.events.formats.common import library_errors

        with library_errors(self.path, "h5py"):
            return self._layout.read(start, stop, sort=False, source=self.path).events

    @property
    def t_first(self) -> int | None:
        return int(self.read_indices(0, 1)["t"][0]) if len(self) else None

    @property
    def t_last(self) -> int | None:
        return int(self.read_indices(len(self) - 1, len(self))["t"][0]) if len(self) else None


class ChunkedEventSource(_EventSource):
    """A forward-only window over :func:`~siamevent.events.io.iter_event_chunks` of any event file."""

    length_known = False

    def __init__(self, path, *, chunk_size: int = STREAM_CHUNK_EVENTS, width=None, height=None,
                 history_us: int = 0, start_us: int | None = None, **read_kw):
        from siamevent.events.io import iter_event_chunks

        self.path = Path(os.fspath(path))
        #: how long before the start of the latest request events are kept (a tracker's search reach)
        self.history_us = int(history_us)
        self._open = lambda: iter_event_chunks(self.path, chunk_size, width=width, height=height, **read_kw)
        self._chunks = self._open() if start_us is None else _events_from(self._open(), int(start_us))
        self._buffer = np.zeros(0, EVENT_DTYPE)
        self._offset = 0  # global index of self._buffer[0]
        self._dropped_t: int | None = None  # time of the last event forgotten
        self._exhausted = False
        self._summary = None
        first = self._next_chunk()
        if first is None:
            self.width, self.height = (width or 0), (height or 0)
        else:
            self.width, self.height = first.width, first.height
            self._buffer = first.events

    def _next_chunk(self) -> EventStream | None:
        for chunk in self._chunks:
            if len(chunk):
                return chunk
        self._exhausted = True
        return None

    def _read_until(self, enough) -> None:
        """Append chunks until ``enough(buffer)`` holds or the file ends."""
        while not self._exhausted and not enough(self._buffer):
            chunk = self._next_chunk()
            if chunk is not None:
                self._buffer = np.concatenate([self._buffer, chunk.events])

    def _drop_before(self, index: int) -> None:
        """Forget events before global ``index``: no later request starts before it."""
        cut = index - self._offset
        if cut > 0:
            self._dropped_t = int(self._buffer["t"][min(cut, len(self._buffer)) - 1])
            self._buffer = self._buffer[cut:].copy()
            self._offset = index

    def search_time(self, t_us: int, side: str = "left") -> int:
        t_us = int(t_us)
        # read until an event lies past t_us, so everything up to it is in the buffer
        self._read_until(lambda buffer: len(buffer) > 0 and int(buffer["t"][-1]) > t_us)
        if self._dropped_t is not None and (t_us < self._dropped_t or (side == "left" and t_us == self._dropped_t)):
            raise TrackingError(
                f"{self.path}: a window at t={t_us} us was requested after the stream moved past "
                f"t={self._dropped_t} us; this reader only goes forward"
            )
        return self._offset + int(np.searchsorted(self._buffer["t"], t_us, side))

    def read_indices(self, start: int, stop: int) -> np.ndarray:
        start = max(int(start), 0)
        stop = int(stop) if stop is not None else None
        if start < self._offset:
            raise TrackingError(
                f"{self.path}: events from index {start} were requested after the stream moved past them "
                f"(index {self._offset}); this reader only goes forward"
            )
        if stop is None:
            self._read_until(lambda buffer: False)
            stop = self._offset + len(self._buffer)
        self._read_until(lambda buffer: self._offset + len(buffer) >= stop)
        window = self._buffer[start - self._offset: max(stop - self._offset, start - self._offset)].copy()
        self._drop_before(self._kept_from(start))
        return window

    def slice_time_tail(self, t0: int, t1: int, deciding_start) -> tuple[EventStream, int]:
        """As :meth:`_EventSource.slice_time_tail`, reading forward: whenever more than
        :data:`TAIL_BLOCK_EVENTS` of the window are buffered and their latest events decide it,
        the events before those (and before ``history_us`` ahead of ``t1``) are dropped."""
        lo = window_start = self.search_time(t0, "right")
        # the latest events are judged again each time the undecided part doubles, not per chunk,
        # so a window that stays undecided costs a linear number of event visits
        judge_at = TAIL_BLOCK_EVENTS
        while not self._exhausted and not (len(self._buffer) and int(self._buffer["t"][-1]) > t1):
            chunk = self._next_chunk()
            if chunk is None:
                break
            self._buffer = np.concatenate([self._buffer, chunk.events])
            if self._offset + len(self._buffer) - lo > judge_at:
                kept_from = self._drop_undecisive(lo, t1, deciding_start)
                judge_at = TAIL_BLOCK_EVENTS if kept_from != lo else 2 * judge_at
                lo = kept_from
        events = self.read_indices(lo, self.search_time(t1, "right"))
        cut = deciding_start(events["x"], events["y"]) if len(events) else None
        if lo == window_start and not cut:
            return self._stream(events), int(t0)
        cut = cut or 0  # events were dropped only once the kept ones decided, and more cannot undecide
        return self._stream(events[cut:]), int(events["t"][cut])

    def _drop_undecisive(self, lo: int, t1: int, deciding_start) -> int:
        """Forget the buffered window events from ``lo`` on that the latest ones make needless;
        returns the window's new first index."""
        window = self._buffer[lo - self._offset:]
        window = window[: int(np.searchsorted(window["t"], t1, "right"))]
        cut = deciding_start(window["x"], window["y"])
        if cut is None:
            return lo
        # a later request reaches back at most history_us before its start, which is after t1
        history = self._offset + int(np.searchsorted(self._buffer["t"], t1 - self.history_us, "right"))
        keep = max(lo, min(lo + cut, history))
        self._drop_before(keep)
        return keep

    def _kept_from(self, start: int) -> int:
        """The first global index to keep after a request from ``start``: ``history_us`` before it."""
        if not self.history_us or not len(self._buffer) or start <= self._offset:
            return start
        # The request began after the event before ``start`` (not at the event at ``start``,
        # which a gap in a sparse stream may put far later), so keep ``history_us`` before that.
        t_before = int(self._buffer["t"][min(start - self._offset, len(self._buffer)) - 1])
        return min(start, self._offset + int(np.searchsorted(self._buffer["t"], t_before - self.history_us, "left")))

    def __len__(self) -> int:
        return self._describe()["num_events"]

    def _describe(self) -> dict:
        # Counting needs a pass over the file; a separate one, so the window is not lost.
        if self._summary is None:
            from siamevent.events.io import _Summary

            summary = _Summary()
            for chunk in self._open():
                summary.add(chunk)
            self._summary = summary.as_dict()
        return self._summary

    @property
    def t_first(self) -> int | None:
        return self._describe()["t_first_us"]

    @property
    def t_last(self) -> int | None:
        return self._describe()["t_last_us"]

    def close(self) -> None:
        self._chunks = iter(())
        self._buffer = np.zeros(0, EVENT_DTYPE)


def _events_from(chunks, start_us: int):
    """The chunks' events from ``start_us`` on: a recording whose first window lies minutes into
    the file is read past, not buffered, up to there; the stream then starts at ``start_us``."""
    for chunk in chunks:
        if len(chunk) and chunk.t_last >= start_us:
            yield EventStream(chunk.events[chunk.search_time(start_us):], chunk.width, chunk.height)


def open_event_source(path, *, history_us: int = 0, start_us: int | None = None,
                      **read_kw) -> HDF5EventSource | ChunkedEventSource:
    """The windowed reader for an event file or a sequence directory (see the module docstring).

    ``history_us``: a forward-only reader keeps the events of that long before each request's
    start, for a tracker whose windows reach back (``TrackerConfig.search_reach_us``).
    ``start_us``: a forward-only reader leaves out the file's events before that time, reading
    past them without keeping them: the stream starts there (windows reaching earlier hold only
    the events from ``start_us`` on).
    """
    from siamevent.events.io import _prepare, resolve_event_file

    resolved = resolve_event_file(path)
    _prepare(resolved, read_kw.get("columns"), read_kw.get("t_unit"))  # the same checks read_events makes
    if resolved.suffix.lower() in (".h5", ".hdf5") and not read_kw.get("sort"):
        return HDF5EventSource(resolved, width=read_kw.get("width"), height=read_kw.get("height"))
    read_kw = {k: v for k, v in read_kw.items() if v is not None and k != "sort"}
    return ChunkedEventSource(resolved, history_us=history_us, start_us=start_us, **read_kw)
