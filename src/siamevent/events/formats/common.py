"""What every format decoder shares: magic checks, library-error wrapping, re-chunking.

Decoders raise :class:`~siamevent.errors.EventFormatError` for anything they
cannot decode, never a bare library exception, so the CLI can print one line.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import warnings
from collections.abc import Iterable, Iterator

import numpy as np

from siamevent.errors import EventFormatError, SiamEventError
from siamevent.events.container import EventStream


class TruncatedFileWarning(UserWarning):
    """A file ends mid-record; only its valid prefix was decoded."""


def warn_truncated(path, problem: str) -> None:
    warnings.warn(f"{path}: {problem}; decoded the valid prefix only", TruncatedFileWarning, stacklevel=3)


def read_head(path: str | os.PathLike, size: int) -> bytes:
    with open(path, "rb") as handle:
        return handle.read(size)


def require_magic(path, magic: bytes, format_name: str) -> None:
    head = read_head(path, len(magic))
    if head != magic:
        raise EventFormatError(
            path,
            f"not in {format_name} format: expected magic bytes {magic!r} at the start, found {head!r}; "
            "check the file extension matches the content",
        )


def import_optional(module: str, extra: str, path, format_name: str):
    """Import a decoder library that is an optional dependency, or say how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise EventFormatError(
            path,
            f"reading {format_name} needs the '{module}' package ({exc}); "
            f"install it with: pip install 'siamevent[{extra}]'",
        ) from exc


@contextlib.contextmanager
def library_errors(path, library: str) -> Iterator[None]:
    """Turn whatever a third-party decoder raises into one EventFormatError."""
    try:
        yield
    except SiamEventError:
        raise
    except (MemoryError, KeyboardInterrupt):
        raise
    except Exception as exc:  # decoders raise RuntimeError, TypeError, OSError, ValueError...
        raise EventFormatError(
            path, f"{library} could not decode the file ({type(exc).__name__}: {exc}); it is corrupt or not this format"
        ) from exc


def rechunk(packets: Iterable[np.ndarray], chunk_size: int) -> Iterator[np.ndarray]:
    """Regroup structured packets (one dtype with x, y, t, p fields) into arrays of ``chunk_size``."""
    pending: list[np.ndarray] = []
    pending_len = 0
    for packet in packets:
        while len(packet):
            take = min(chunk_size - pending_len, len(packet))
            pending.append(packet[:take])
            pending_len += take
            packet = packet[take:]
            if pending_len == chunk_size:
                yield np.concatenate(pending)
                pending, pending_len = [], 0
    if pending_len:
        yield np.concatenate(pending)


def stream_from_array(events: np.ndarray, width, height, *, sort: bool, source) -> EventStream:
    return EventStream.from_arrays(
        events["x"], events["y"], events["t"], events["p"], width, height, sort=sort, source=source
    )
