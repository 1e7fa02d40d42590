"""NumPy files: ``.npy`` structured arrays and ``.npz`` archives.

Accepted layouts:

* ``.npy`` holding a structured array with fields ``x, y, t, p`` (any integer or bool
  dtypes, e.g. tonic's ``events_struct``);
* ``.npz`` with arrays ``x, y, t, p`` (what :func:`write_npz` writes) plus optional
  scalars ``width``, ``height`` or a ``sensor_size`` array ``(W, H[, 2])``;
* ``.npz`` holding one structured array (under any name) with those fields.
"""

from __future__ import annotations

import numpy as np

from siamevent.errors import EventFormatError, SiamEventError
from siamevent.events.container import EventStream
from siamevent.events.formats.common import require_magic, short_reason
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
    names = array.dtype.names or ()
    missing = [f for f in FIELDS if f not in names]
    if missing:
        raise EventFormatError(
            path, f"structured array has fields {list(names)} but lacks {missing}; it needs x, y, t, p"
        )
    return EventStream.from_arrays(
        *(array[f] for f in FIELDS), width=width, height=height, sort=sort, source=path
    )


def read_npy(path, *, width=None, height=None, sort=False) -> EventStream:
    require_magic(path, NPY_MAGIC, ".npy")
    with open(path, "rb") as handle:
        array = _load(path, handle, ".npy")
    if array.dtype.names is None:
        raise EventFormatError(
            path, f"holds a plain {array.dtype} array of shape {array.shape}; expected a structured array with x, y, t, p fields"
        )
    return _structured(path, array.reshape(-1), width, height, sort)


def _scalar(path, archive, key: str) -> int | None:
    if key not in archive.files:
        return None
    value = archive[key]
    if value.size != 1 or value.dtype.kind not in "iu":
        raise EventFormatError(path, f"'{key}' must be one integer, got {value.dtype} of shape {value.shape}")
    return int(value.reshape(()))


def read_npz(path, *, width=None, height=None, sort=False) -> EventStream:
    require_magic(path, NPZ_MAGIC, ".npz (zip)")
    try:
        with open(path, "rb") as handle, _load(path, handle, ".npz") as archive:
            files = set(archive.files)
            if "sensor_size" in files:
                size = archive["sensor_size"].reshape(-1)
                file_width, file_height = int(size[0]), int(size[1])
            else:
                file_width, file_height = _scalar(path, archive, "width"), _scalar(path, archive, "height")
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
