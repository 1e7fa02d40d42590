"""NumPy files: ``.npy`` structured arrays and ``.npz`` archives.

Accepted layouts:

* ``.npy`` holding a structured array with fields ``x, y, t, p`` (any integer or bool
  dtypes, e.g. tonic's ``events_struct``);
* ``.npz`` with arrays ``x, y, t, p`` (what :func:`write_npz` writes) plus optional
  scalars ``width``, ``height`` or a ``sensor_size`` array ``(W, H[, 2])``;
* ``.npz`` holding one structured array (under any name) with those fields.

:func:`iter_npy_chunks` and :func:`iter_npz_chunks` read ``chunk_size`` records at a
time from the file (or from the archive members' decompressing streams), so memory
stays bounded whatever the array's size. Without a sensor size (a ``.npy``, or an
archive without ``width``/``height``) they first pass over the coordinates once for
their maxima, as the whole-file read does.
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import numpy as np

from siamevent.errors import EventFormatError, SiamEventError
from siamevent.events.container import EVENT_DTYPE, EventStream
from siamevent.events.formats.common import (
    complete_sensor_size,
    require_magic,
    short_reason,
    stream_from_array,
    streams_from_fields,
)
from siamevent.io_utils import atomic_path

NPY_MAGIC = b"\x93NUMPY"
NPZ_MAGIC = b"PK\x03\x04"
FIELDS = ("x", "y", "t", "p")


def _load(path, handle, kind: str):
    # A damaged header or stream fails deep inside numpy, zipfile or zlib with whatever
    # they raise (ValueError, tokenize.TokenError, zlib.error, BadZipFile, EOFError...).
    try:
        return np.load(handle, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - every decode failure is the file's
        raise EventFormatError(
            path, f"cannot load {kind} ({type(exc).__name__}: {short_reason(exc)}); the file is truncated or not {kind}"
        ) from exc


def _structured(path, array: np.ndarray, width, height, sort) -> EventStream:
    _fields_of(path, array.dtype)
    return stream_from_array(array, width, height, sort=sort, source=path)


def read_npy(path, *, width=None, height=None, sort=False) -> EventStream:
    require_magic(path, NPY_MAGIC, ".npy")
    with open(path, "rb") as handle:
        array = _load(path, handle, ".npy")
    return _structured(path, array.reshape(-1), width, height, sort)


def _scalar(path, archive, key: str) -> int | None:
    if key not in archive.files:
        return None
    value = archive[key]
    if value.size != 1 or value.dtype.kind not in "iu":
        raise EventFormatError(path, f"'{key}' must be one integer, got {value.dtype} of shape {value.shape}")
    return int(value.reshape(()))


def _declared_size(path, archive) -> tuple[int | None, int | None]:
    """The archive's ``sensor_size`` ``(W, H[, ...])``, else its ``width`` / ``height`` scalars."""
    if "sensor_size" in archive.files:
        size = archive["sensor_size"].reshape(-1)
        return int(size[0]), int(size[1])
    return _scalar(path, archive, "width"), _scalar(path, archive, "height")


def read_npz(path, *, width=None, height=None, sort=False) -> EventStream:
    require_magic(path, NPZ_MAGIC, ".npz (zip)")
    try:
        with open(path, "rb") as handle, _load(path, handle, ".npz") as archive:
            files = set(archive.files)
            file_width, file_height = _declared_size(path, archive)
            width = width if width is not None else file_width
            height = height if height is not None else file_height
            if set(FIELDS) <= files:
                return EventStream.from_arrays(
                    *(archive[f] for f in FIELDS), width=width, height=height, sort=sort, source=path
                )
            structured = [name for name in archive.files if archive[name].dtype.names]
            if len(structured) == 1:
                return _structured(path, archive[structured[0]].reshape(-1), width, height, sort)
    except SiamEventError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged member fails in zipfile or zlib with their own types
        raise EventFormatError(
            path, f"cannot read .npz member ({type(exc).__name__}: {short_reason(exc)}); the archive is damaged"
        ) from exc
    raise EventFormatError(
        path,
        f"archive holds {sorted(files)}; expected arrays x, y, t, p (and width, height) or one structured array",
    )


def write_npz(stream: EventStream, path) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez_compressed(
                handle,
                x=stream.x,
                y=stream.y,
                t=stream.t,
                p=stream.p,
                width=np.int64(stream.width),
                height=np.int64(stream.height),
            )


#: bytes copied at a time from a spilled column into its archive member
_COPY_BYTES = 1 << 18


@contextmanager
def npz_event_writer(path, width: int, height: int) -> Iterator[Callable[[EventStream], None]]:
    """Yield ``append(stream)``: the archive :func:`write_npz` writes, built in bounded memory.

    A zip member is written whole before the next, and the archive stores each column as
    its own member, so the appended chunks first go to one raw file per column in a
    temporary folder beside ``path`` (disk: 13 bytes per event); each column is then
    deflated into its ``.npy`` member, header first. The archive appears at ``path`` only
    once the block ends without error.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dtypes = {name: EVENT_DTYPE[name] for name in FIELDS}
    count = 0
    with tempfile.TemporaryDirectory(prefix=f".{path.name}.", dir=path.parent) as spill, ExitStack() as columns:
        raw = {name: columns.enter_context(open(Path(spill) / name, "wb")) for name in FIELDS}

        def append(stream: EventStream) -> None:
            nonlocal count
            for name in FIELDS:
                np.ascontiguousarray(stream.events[name], dtype=dtypes[name]).tofile(raw[name])
            count += len(stream)

        yield append
        columns.close()
        with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
            for name in FIELDS:
                with archive.open(f"{name}.npy", "w", force_zip64=True) as member, \
                        open(Path(spill) / name, "rb") as column:
                    np.lib.format.write_array_header_1_0(member, {
                        "descr": np.lib.format.dtype_to_descr(dtypes[name]), "fortran_order": False,
                        "shape": (count,)})
                    shutil.copyfileobj(column, member, _COPY_BYTES)
            for name, value in (("width", width), ("height", height)):
                with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asarray(np.int64(value)), allow_pickle=False)


# ------------------------------------------------------------------ chunked reading
@contextmanager
def _decoding(path, kind: str):
    """Turn whatever numpy, zipfile or zlib raise on damaged data into one EventFormatError."""
    try:
        yield
    except SiamEventError:
        raise
    except Exception as exc:  # noqa: BLE001 - every decode failure is the file's
        raise EventFormatError(
            path, f"cannot read {kind} ({type(exc).__name__}: {short_reason(exc)}); the file is truncated or damaged"
        ) from exc


def _array_header(path, handle, kind: str) -> tuple[int, np.dtype]:
    """``(count, dtype)`` of the array whose ``.npy`` header starts at ``handle``'s position."""
    version = np.lib.format.read_magic(handle)
    header_readers = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
    if version not in header_readers:
        raise EventFormatError(
            path, f"{kind} has format version {version[0]}.{version[1]}; versions 1.0 and 2.0 are read")
    shape, _, dtype = header_readers[version](handle)
    if dtype.hasobject:
        raise EventFormatError(path, f"{kind} holds Python objects ({dtype}); only plain numeric arrays are read")
    return int(np.prod(shape, dtype=np.int64)), dtype


class _RecordReader:
    """``count`` records of ``dtype`` read from a binary stream, at most ``n`` at a time."""

    def __init__(self, path, handle, kind: str):
        self.path, self.handle, self.kind = path, handle, kind
        self.count, self.dtype = _array_header(path, handle, kind)
        self.left = self.count

    def read(self, n: int) -> np.ndarray:
        n = min(n, self.left)
        data = self.handle.read(n * self.dtype.itemsize)
        if len(data) != n * self.dtype.itemsize:
            raise EventFormatError(
                self.path, f"{self.kind} ends after {self.count - self.left + len(data) // self.dtype.itemsize:,} "
                f"of the {self.count:,} records its header declares; the file is truncated"
            )
        self.left -= n
        return np.frombuffer(data, dtype=self.dtype)


def _fields_of(path, dtype: np.dtype) -> None:
    names = dtype.names or ()
    if not names:
        raise EventFormatError(
            path, f"holds a plain {dtype} array; expected a structured array with x, y, t, p fields"
        )
    missing = [f for f in FIELDS if f not in names]
    if missing:
        raise EventFormatError(
            path, f"structured array has fields {list(names)} but lacks {missing}; it needs x, y, t, p")


def _structured_chunks(path, reader: _RecordReader, chunk_size: int) -> Iterator[np.ndarray]:
    """The records of a structured array with x, y, t, p fields, ``chunk_size`` at a time."""
    _fields_of(path, reader.dtype)
    while reader.left:
        yield reader.read(chunk_size)


def _npy_records(path, chunk_size: int) -> Iterator[np.ndarray]:
    with open(path, "rb") as handle, _decoding(path, ".npy"):
        yield from _structured_chunks(path, _RecordReader(path, handle, ".npy"), chunk_size)


def iter_npy_chunks(path, chunk_size: int, *, width=None, height=None) -> Iterator[EventStream]:
    require_magic(path, NPY_MAGIC, ".npy")
    width, height = complete_sensor_size(width, height, lambda: _npy_records(path, chunk_size))
    yield from streams_from_fields(path, _npy_records(path, chunk_size), width, height)


def _member(archive: zipfile.ZipFile, name: str) -> str | None:
    for candidate in (name + ".npy", name):
        if candidate in archive.namelist():
            return candidate
    return None


def _archive_layout(path, archive: zipfile.ZipFile) -> tuple[list[str] | str, int | None, int | None]:
    """The members holding x, y, t, p (or the one structured member), and the declared sensor size."""
    with np.load(path, allow_pickle=False) as whole:
        files = set(whole.files)
        width, height = _declared_size(path, whole)
    if set(FIELDS) <= files:
        return [_member(archive, f) for f in FIELDS], width, height
    structured = []
    for name in sorted(files):
        with archive.open(_member(archive, name)) as handle:
            if _array_header(path, handle, ".npz member")[1].names:
                structured.append(name)
    if len(structured) == 1:
        return _member(archive, structured[0]), width, height
    raise EventFormatError(
        path,
        f"archive holds {sorted(files)}; expected arrays x, y, t, p (and width, height) or one structured array",
    )


def _npz_fields(path, members, chunk_size: int) -> Iterator:
    """Chunks of the archive's events: structured records of its one member, or dicts of x, y, t, p."""
    with ExitStack() as stack, _decoding(path, ".npz member"):
        archive = stack.enter_context(zipfile.ZipFile(path))
        names = [members] if isinstance(members, str) else members
        readers = [_RecordReader(path, stack.enter_context(archive.open(m)), f".npz member {m}") for m in names]
        if isinstance(members, str):
            yield from _structured_chunks(path, readers[0], chunk_size)
        else:
            counts = {r.count for r in readers}
            if len(counts) != 1:
                raise EventFormatError(path, f"arrays x, y, t, p have different lengths {[r.count for r in readers]}")
            while readers[0].left:
                yield dict(zip(FIELDS, (r.read(chunk_size) for r in readers)))
        for reader in readers:  # reading a member to its end checks its CRC
            if reader.handle.read(1):
                raise EventFormatError(path, f"{reader.kind} holds more bytes than its header declares")


def iter_npz_chunks(path, chunk_size: int, *, width=None, height=None) -> Iterator[EventStream]:
    require_magic(path, NPZ_MAGIC, ".npz (zip)")
    with _decoding(path, ".npz"), zipfile.ZipFile(path) as archive:
        members, file_width, file_height = _archive_layout(path, archive)
    width, height = complete_sensor_size(file_width if width is None else width,
                                         file_height if height is None else height,
                                         lambda: _npz_fields(path, members, chunk_size))
    yield from streams_from_fields(path, _npz_fields(path, members, chunk_size), width, height)
