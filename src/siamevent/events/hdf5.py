"""siamevent's canonical HDF5 event file, DSEC-compatible, and a reader for DSEC's own files.

Layout written here::

    /events/x  uint16      /events/y  uint16
    /events/t  int64 µs    /events/p  uint8 (0 = OFF, 1 = ON)
    /ms_to_idx uint64      ms_to_idx[k] = first event with t >= ms_to_idx_origin_us + 1000 k
    /t_offset  int64 = 0   (DSEC readers add it to events/t; our times are already absolute)
    root attrs: format="siamevent", version, width, height, ms_to_idx_origin_us

All event datasets are chunked, shuffled and gzip-compressed, and resizable, so a
file can be written chunk by chunk. DSEC files (``events/t`` uint32 relative to the
``t_offset`` dataset, ``ms_to_idx`` from 0, no size attributes) read the same way;
their sensor size comes from the caller, attributes, or the largest coordinate + 1.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator

import h5py
import numpy as np

from siamevent.errors import EventFormatError
from siamevent.events.container import EventStream
from siamevent.events.formats.common import library_errors
from siamevent.io_utils import atomic_path

FORMAT_NAME = "siamevent"
FORMAT_VERSION = 1
FIELD_DTYPES = {"x": np.uint16, "y": np.uint16, "t": np.int64, "p": np.uint8}
CHUNK_EVENTS = 1 << 16
SCAN_EVENTS = 1 << 20


# ------------------------------------------------------------------ writing
class _Appender:
    """Grows the event datasets and builds ms_to_idx as chunks arrive."""

    def __init__(self, h5, width: int, height: int):
        self.h5, self.width, self.height = h5, int(width), int(height)
        group = h5.create_group("events")
        self.datasets = {
            name: group.create_dataset(
                name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(CHUNK_EVENTS,),
                compression="gzip", compression_opts=1, shuffle=True,
            )
            for name, dtype in FIELD_DTYPES.items()
        }
        self.count = 0
        self.last_t: int | None = None
        self.origin: int | None = None
        self.ms_to_idx: list[np.ndarray] = []
        self.next_ms = 0

    def append(self, stream: EventStream) -> None:
        if stream.sensor_size != (self.width, self.height):
            raise EventFormatError(
                self.h5.filename,
                f"chunk sensor size {stream.sensor_size} differs from the file's {(self.width, self.height)}",
            )
        n = len(stream)
        if n == 0:
            return
        t = stream.t
        if self.last_t is not None and int(t[0]) < self.last_t:
            raise EventFormatError(
                self.h5.filename, f"chunk starts at t={int(t[0])} us, before the previous chunk's end {self.last_t} us"
            )
        for name, dataset in self.datasets.items():
            dataset.resize((self.count + n,))
            dataset[self.count:] = stream.events[name]
        if self.origin is None:
            self.origin = (int(t[0]) // 1000) * 1000
        last_ms = (int(t[-1]) - self.origin) // 1000
        boundaries = self.origin + 1000 * np.arange(self.next_ms, last_ms + 1, dtype=np.int64)
        self.ms_to_idx.append(self.count + np.searchsorted(t, boundaries, "left").astype(np.uint64))
        self.next_ms = last_ms + 1
        self.count += n
        self.last_t = int(t[-1])

    def finish(self) -> None:
        if self.count:
            # One entry past the last event's millisecond, so every event lies below some entry.
            self.ms_to_idx.append(np.array([self.count], dtype=np.uint64))
        ms_to_idx = np.concatenate(self.ms_to_idx) if self.ms_to_idx else np.zeros(0, np.uint64)
        self.h5.create_dataset("ms_to_idx", data=ms_to_idx, compression="gzip", compression_opts=1)
        self.h5.create_dataset("t_offset", data=np.int64(0))
        attrs = self.h5.attrs
        attrs["format"] = FORMAT_NAME
        attrs["version"] = FORMAT_VERSION
        attrs["width"] = self.width
        attrs["height"] = self.height
        attrs["ms_to_idx_origin_us"] = 0 if self.origin is None else self.origin


@contextlib.contextmanager
def hdf5_event_writer(path, width: int, height: int) -> Iterator[Callable[[EventStream], None]]:
    """Yield ``append(stream)``; the file appears at ``path`` only once the block ends without error."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as h5:
        appender = _Appender(h5, width, height)
        yield appender.append
        appender.finish()


def write_hdf5(stream: EventStream, path) -> None:
    with hdf5_event_writer(path, stream.width, stream.height) as append:
        append(stream)


# ------------------------------------------------------------------ reading
class _Layout:
    """Where the x, y, t, p datasets are, their time offset and the sensor size."""

    def __init__(self, path, h5, group, width, height):
        missing = [name for name in FIELD_DTYPES if name not in group]
        if missing:
            raise EventFormatError(
                path,
                f"HDF5 file lacks dataset(s) {['events/' + m for m in missing]} (found {sorted(group.keys())}); "
                "expected siamevent/DSEC layout events/{x,y,t,p}",
            )
        self.datasets = {name: group[name] for name in FIELD_DTYPES}
        lengths = {name: ds.shape for name, ds in self.datasets.items()}
        if len(set(lengths.values())) != 1 or len(next(iter(lengths.values()))) != 1:
            raise EventFormatError(path, f"event datasets must be 1-D and of equal length, got shapes {lengths}")
        for name, ds in self.datasets.items():
            if ds.dtype.kind not in "iub":
                raise EventFormatError(path, f"dataset events/{name} has dtype {ds.dtype}; expected integers (t in us)")
        self.count = lengths["x"][0]
        self.t_offset = int(h5["t_offset"][()]) if "t_offset" in h5 else 0
        self.ms_to_idx = h5["ms_to_idx"] if "ms_to_idx" in h5 else None
        self.ms_origin = int(h5.attrs.get("ms_to_idx_origin_us", 0))
        attrs = {**dict(group.attrs), **dict(h5.attrs)}
        self.width = width if width is not None else _int_attr(attrs, "width")
        self.height = height if height is not None else _int_attr(attrs, "height")
        if self.width is None or self.height is None:
            max_x, max_y = self._max_coordinates()
            self.width = self.width if self.width is not None else max_x + 1
            self.height = self.height if self.height is not None else max_y + 1

    def _max_coordinates(self) -> tuple[int, int]:
        max_x = max_y = -1
        for start in range(0, self.count, SCAN_EVENTS):
            max_x = max(max_x, int(self.datasets["x"][start:start + SCAN_EVENTS].max()))
            max_y = max(max_y, int(self.datasets["y"][start:start + SCAN_EVENTS].max()))
        return max_x, max_y

    def read(self, start: int, stop: int, *, sort: bool, source) -> EventStream:
        fields = {name: ds[start:stop] for name, ds in self.datasets.items()}
        fields["t"] = fields["t"].astype(np.int64) + self.t_offset
        return EventStream.from_arrays(**fields, width=self.width, height=self.height, sort=sort, source=source)

    def index_range(self, t0: int, t1: int) -> tuple[int, int]:
        """Indices of events with ``t0 <= t < t1``, narrowed by ms_to_idx before a binary search."""
        lo, hi = 0, self.count
        if self.ms_to_idx is not None and len(self.ms_to_idx):
            k0 = (t0 - self.t_offset - self.ms_origin) // 1000
            k1 = -((self.ms_origin + self.t_offset - t1) // 1000)  # ceil division
            if k0 >= len(self.ms_to_idx):
                lo = self.count
            elif k0 > 0:
                lo = int(self.ms_to_idx[k0])
            if 0 <= k1 < len(self.ms_to_idx):
                hi = int(self.ms_to_idx[k1])
            elif k1 < 0:
                hi = 0
            lo = min(lo, hi)
        t = self.datasets["t"][lo:hi].astype(np.int64) + self.t_offset
        return lo + int(np.searchsorted(t, t0, "left")), lo + int(np.searchsorted(t, t1, "left"))


def _int_attr(attrs: dict, key: str) -> int | None:
    value = attrs.get(key)
    if value is None:
        return None
    return int(np.asarray(value).reshape(()))


@contextlib.contextmanager
def _open(path, width=None, height=None) -> Iterator[_Layout]:
    if not h5py.is_hdf5(os.fspath(path)):
        raise EventFormatError(path, "not an HDF5 file (no HDF5 signature); check the extension matches the content")
    with library_errors(path, "h5py"), h5py.File(path, "r") as h5:
        group = h5["events"] if isinstance(h5.get("events"), h5py.Group) else h5
        yield _Layout(path, h5, group, width, height)


#: the layout of an open file, for readers that keep it open across many reads
open_layout = _open


def read_hdf5(path, *, width=None, height=None, sort=False) -> EventStream:
    with _open(path, width, height) as layout:
        return layout.read(0, layout.count, sort=sort, source=path)


def read_hdf5_time_range(path, t0: int, t1: int, *, width=None, height=None) -> EventStream:
    """Events with ``t0 <= t < t1`` only, read without loading the rest of the file."""
    with _open(path, width, height) as layout:
        start, stop = layout.index_range(int(t0), int(t1))
        return layout.read(start, stop, sort=False, source=path)


def iter_hdf5_chunks(path, chunk_size: int, *, width=None, height=None) -> Iterator[EventStream]:
    with _open(path, width, height) as layout:
        for start in range(0, layout.count, chunk_size):
            yield layout.read(start, min(start + chunk_size, layout.count), sort=False, source=path)
