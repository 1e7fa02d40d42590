"""Read, write, stream and describe event files, choosing the decoder by extension.

Every decoder checks the file's magic bytes before decoding and raises
:class:`~siamevent.errors.EventFormatError` (cannot decode) or
:class:`~siamevent.errors.EventValidationError` (decoded events break an invariant),
naming the file. See ``docs/formats.md`` for the formats and their conversions.
"""

from __future__ import annotations

import importlib
import itertools
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from siamevent.errors import EventFormatError, EventValidationError
from siamevent.events.container import EventStream
from siamevent.events.formats.common import warn_no_events

SEQUENCE_EVENTS_FILE = "events.h5"
DEFAULT_CHUNK_SIZE = 1_000_000


@dataclass(frozen=True)
class EventFormat:
    name: str
    reader: str  # "module:function", imported on first use to keep `siamevent --help` fast
    chunk_reader: str  # "module:function" yielding chunks, memory bounded by the chunk size
    text: bool = False
    #: the file states its event count (HDF5 shapes, NumPy arrays, text lines), so 0 events
    #: is what it holds. Camera formats are streams of records: a non-empty one that decodes
    #: to nothing is damaged or not the recording meant, and reading it warns.
    stores_count: bool = False

    def load(self, attr: str):
        return _import_function(getattr(self, attr))


def _import_function(spec: str):
    """The function ``module:function`` names (formats are imported only when used)."""
    module, _, function = spec.partition(":")
    return getattr(importlib.import_module(module), function)


_F = "siamevent.events.formats"
FORMATS = {
    ".aedat4": EventFormat("AEDAT 4", f"{_F}.aedat4:read_aedat4", f"{_F}.aedat4:iter_aedat4_chunks"),
    ".aedat": EventFormat("AEDAT 2.0", f"{_F}.aedat2:read_aedat2", f"{_F}.aedat2:iter_aedat2_chunks"),
    ".raw": EventFormat(
        "Prophesee RAW (EVT 2.0/3.0)", f"{_F}.prophesee:read_prophesee_raw", f"{_F}.prophesee:iter_prophesee_raw_chunks"
    ),
    ".dat": EventFormat(
        "Prophesee DAT", f"{_F}.prophesee:read_prophesee_dat", f"{_F}.prophesee:iter_prophesee_dat_chunks"
    ),
    ".es": EventFormat(
        "Event Stream", f"{_F}.eventstream:read_event_stream", f"{_F}.eventstream:iter_event_stream_chunks"
    ),
    ".h5": EventFormat(
        "HDF5", "siamevent.events.hdf5:read_hdf5", "siamevent.events.hdf5:iter_hdf5_chunks", stores_count=True
    ),
    ".hdf5": EventFormat(
        "HDF5", "siamevent.events.hdf5:read_hdf5", "siamevent.events.hdf5:iter_hdf5_chunks", stores_count=True
    ),
    ".txt": EventFormat("text", f"{_F}.text:read_text", f"{_F}.text:iter_text_chunks", text=True, stores_count=True),
    ".csv": EventFormat("text", f"{_F}.text:read_text", f"{_F}.text:iter_text_chunks", text=True, stores_count=True),
    ".npz": EventFormat("NumPy archive", f"{_F}.numpy_io:read_npz", f"{_F}.numpy_io:iter_npz_chunks",
                        stores_count=True),
    ".npy": EventFormat("NumPy array", f"{_F}.numpy_io:read_npy", f"{_F}.numpy_io:iter_npy_chunks",
                        stores_count=True),
}
WRITERS = {
    ".h5": "siamevent.events.hdf5:write_hdf5",
    ".hdf5": "siamevent.events.hdf5:write_hdf5",
    ".npz": f"{_F}.numpy_io:write_npz",
    ".txt": f"{_F}.text:write_text",
    ".csv": f"{_F}.text:write_text",
}

#: writers that take chunks: ``writer(path, width, height)`` yields ``append(stream)``
CHUNK_WRITERS = {
    ".h5": "siamevent.events.hdf5:hdf5_event_writer",
    ".hdf5": "siamevent.events.hdf5:hdf5_event_writer",
    ".npz": f"{_F}.numpy_io:npz_event_writer",
}


def resolve_event_file(path: str | os.PathLike) -> Path:
    """The event file a path names: the file itself, or ``events.h5`` of a sequence directory."""
    path = Path(os.fspath(path))
    if path.is_dir():
        inner = path / SEQUENCE_EVENTS_FILE
        if not inner.is_file():
            raise EventFormatError(path, f"is a directory without {SEQUENCE_EVENTS_FILE}; pass an event file or a sequence directory")
        return inner
    if not path.exists():
        raise EventFormatError(path, "no such file; check the path")
    if not path.is_file():
        raise EventFormatError(path, "is not a regular file")
    return path


def event_format(path: str | os.PathLike) -> EventFormat:
    suffix = Path(os.fspath(path)).suffix.lower()
    if suffix not in FORMATS:
        raise EventFormatError(
            path, f"unknown event file extension {suffix or '(none)'!r}; supported: {', '.join(sorted(FORMATS))}"
        )
    return FORMATS[suffix]


def _prepare(path, columns, t_unit) -> tuple[Path, EventFormat, dict]:
    path = resolve_event_file(path)
    fmt = event_format(path)
    if os.path.getsize(path) == 0:
        raise EventFormatError(path, f"file is empty (0 bytes); expected {fmt.name} data")
    if fmt.text:
        return path, fmt, {"columns": columns, "t_unit": t_unit}
    if columns is not None or t_unit is not None:
        raise EventFormatError(path, f"columns / t_unit apply to text files only, not {fmt.name}")
    return path, fmt, {}


def read_events(
    path: str | os.PathLike,
    *,
    sort: bool = False,
    columns: str | None = None,
    width: int | None = None,
    height: int | None = None,
    t_unit: str | None = None,
) -> EventStream:
    """Decode a whole event file (or a sequence directory's ``events.h5``) into a validated stream.

    ``width``/``height`` override the file's sensor size; ``columns``/``t_unit`` are
    for text files (``"t,x,y,p"`` and ``"s"`` by default). ``sort=True`` sorts
    unsorted timestamps with a warning instead of raising.
    """
    path, fmt, extra = _prepare(path, columns, t_unit)
    stream = fmt.load("reader")(path, width=width, height=height, sort=sort, **extra)
    if not len(stream) and not fmt.stores_count:
        warn_no_events(path, fmt.name)
    return stream


def iter_event_chunks(
    path: str | os.PathLike,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    *,
    columns: str | None = None,
    width: int | None = None,
    height: int | None = None,
    t_unit: str | None = None,
) -> Iterator[EventStream]:
    """Yield consecutive streams of at most ``chunk_size`` events (a few more for EVT 3.0).

    Every format is decoded incrementally (text and NumPy files without a sensor size
    take one extra pass for their largest coordinates). Concatenated,
    the chunks equal :func:`read_events` of the same file.
    """
    if int(chunk_size) <= 0:
        raise EventFormatError(path, f"chunk_size must be positive, got {chunk_size}")
    path, fmt, extra = _prepare(path, columns, t_unit)
    chunks = fmt.load("chunk_reader")(path, int(chunk_size), width=width, height=height, **extra)
    last_t = None
    total = 0
    for index, chunk in enumerate(chunks):
        total += len(chunk)
        if len(chunk) and last_t is not None and chunk.t_first < last_t:
            raise EventValidationError(
                f"field 't' decreases between chunks {index - 1} and {index} ({last_t} -> {chunk.t_first} us); "
                "read the whole file with sort=True (CLI: --sort) instead",
                path,
            )
        if len(chunk):
            last_t = chunk.t_last
        yield chunk
    if total == 0 and not fmt.stores_count:
        warn_no_events(path, fmt.name)


def write_events(stream: EventStream, path: str | os.PathLike) -> None:
    """Write atomically: ``.h5``/``.hdf5`` (canonical), ``.npz``, or ``.txt``/``.csv`` (``t[s] x y p``)."""
    suffix = Path(os.fspath(path)).suffix.lower()
    if suffix not in WRITERS:
        raise EventFormatError(
            path, f"cannot write extension {suffix or '(none)'!r}; writable: {', '.join(sorted(WRITERS))}"
        )
    _import_function(WRITERS[suffix])(stream, path)


class _Summary:
    """Accumulates ``EventStream.summary()`` figures (and sum of t - t_first) over chunks."""

    def __init__(self):
        self.num_events = self.num_positive = self.sum_x = self.sum_y = self.sum_t = 0
        self.t_first = self.t_last = None
        self.width = self.height = 0

    def add(self, chunk: EventStream) -> None:
        self.width, self.height = chunk.width, chunk.height
        if not len(chunk):
            return
        if self.t_first is None:
            self.t_first = chunk.t_first
        self.num_events += len(chunk)
        self.num_positive += int(np.count_nonzero(chunk.p))
        self.sum_x += int(chunk.x.sum(dtype=np.int64))
        self.sum_y += int(chunk.y.sum(dtype=np.int64))
        self.sum_t += int((chunk.t - self.t_first).sum(dtype=np.int64))
        self.t_last = chunk.t_last

    def as_dict(self) -> dict:
        duration = self.t_last - self.t_first if self.num_events else 0
        return {
            "num_events": self.num_events,
            "width": self.width,
            "height": self.height,
            "t_first_us": self.t_first,
            "t_last_us": self.t_last,
            "duration_us": duration,
            "num_positive": self.num_positive,
            "sum_x": self.sum_x,
            "sum_y": self.sum_y,
            "sum_t_minus_first": self.sum_t,
            "event_rate_hz": self.num_events / (duration * 1e-6) if duration > 0 else None,
        }


def _progress(description: str):
    from tqdm import tqdm

    return tqdm(desc=description, unit="ev", unit_scale=True, disable=not sys.stderr.isatty(), leave=False)


def describe_events(
    path: str | os.PathLike,
    *,
    sort: bool = False,
    columns: str | None = None,
    width: int | None = None,
    height: int | None = None,
    t_unit: str | None = None,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> dict:
    """The figures ``siamevent info`` prints, computed chunk by chunk (bounded memory unless ``sort``)."""
    resolved = resolve_event_file(path)
    summary = _Summary()
    read_kw = {"columns": columns, "width": width, "height": height, "t_unit": t_unit}
    if sort:
        summary.add(read_events(resolved, sort=True, **read_kw))
    else:
        with _progress(f"reading {resolved.name}") as bar:
            for chunk in iter_event_chunks(resolved, chunk_size, **read_kw):
                summary.add(chunk)
                bar.update(len(chunk))
    return {"path": str(resolved), "format": event_format(resolved).name, **summary.as_dict()}


def convert_events(
    source: str | os.PathLike,
    destination: str | os.PathLike,
    *,
    sort: bool = False,
    columns: str | None = None,
    width: int | None = None,
    height: int | None = None,
    t_unit: str | None = None,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> dict:
    """Convert an event file to ``.h5``/``.hdf5``/``.npz``/``.txt``/``.csv``, keeping every event.

    HDF5 and ``.npz`` output (without ``sort``) is written chunk by chunk in bounded memory
    (``.npz`` spills its columns to a temporary folder beside ``destination`` first).
    Returns the summary of the events written.
    """
    read_kw = {"columns": columns, "width": width, "height": height, "t_unit": t_unit}
    suffix = Path(os.fspath(destination)).suffix.lower()
    if suffix not in WRITERS:
        raise EventFormatError(
            destination, f"cannot write extension {suffix or '(none)'!r}; writable: {', '.join(sorted(WRITERS))}"
        )
    summary = _Summary()
    chunks = iter_event_chunks(source, chunk_size, **read_kw) if suffix in CHUNK_WRITERS and not sort else None
    first = next(chunks, None) if chunks is not None else None
    if first is not None:
        writer = _import_function(CHUNK_WRITERS[suffix])
        with writer(destination, first.width, first.height) as append, _progress("converting") as bar:
            for chunk in itertools.chain([first], chunks):
                append(chunk)
                summary.add(chunk)
                bar.update(len(chunk))
    else:
        stream = read_events(source, sort=sort, **read_kw)
        write_events(stream, destination)
        summary.add(stream)
    return {"path": str(destination), **summary.as_dict()}
