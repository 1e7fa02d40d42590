"""What every format decoder shares: magic checks, library-error wrapping, re-chunking.

Decoders raise :class:`~siamevent.errors.EventFormatError` for anything they
cannot decode, never a bare library exception, so the CLI can print one line.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
import tempfile
import warnings
from collections.abc import Iterable, Iterator

import numpy as np

from siamevent.errors import EventFormatError, SiamEventError
from siamevent.events.container import EventStream


class TruncatedFileWarning(UserWarning):
    """A file ends mid-record; only its valid prefix was decoded."""


def warn_truncated(path, problem: str) -> None:
    warnings.warn(f"{path}: {problem}; decoded the valid prefix only", TruncatedFileWarning, stacklevel=3)


class LibraryMessageWarning(UserWarning):
    """A decoder library printed a message to the terminal while it still returned events."""


#: at most this much of what a library prints is kept for our one-line message
NATIVE_MESSAGE_LIMIT = 200


class NativeOutput:
    """What a C library wrote to file descriptors 1 and 2 inside :func:`native_output`."""

    def __init__(self):
        self.text = ""

    @property
    def one_line(self) -> str:
        lines = [line.strip() for line in self.text.splitlines() if line.strip()]
        joined = " / ".join(dict.fromkeys(lines))  # the same line printed per chunk counts once
        return joined if len(joined) <= NATIVE_MESSAGE_LIMIT else joined[:NATIVE_MESSAGE_LIMIT] + "..."


def _flush_c_stdio() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no libc symbol table (e.g. some Windows builds): nothing buffered to flush
        pass


@contextlib.contextmanager
def native_output() -> Iterator[NativeOutput]:
    """Capture what C code prints to fds 1 and 2 (expelliarmus prints "ERROR: ..." there).

    Python-level redirection cannot see C ``printf``/``fprintf``, so the file
    descriptors themselves are pointed at a temporary file for the duration of the
    block, and C stdio buffers are flushed before they are restored.
    """
    captured = NativeOutput()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:  # no fds 1/2 (a daemon): nothing would reach a terminal anyway
        yield captured
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            yield captured
        finally:
            _flush_c_stdio()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            captured.text = sink.read().decode("utf-8", "replace")


class EmptyEventFileWarning(UserWarning):
    """A non-empty file decoded to zero events (a header without events, or all of it unusable)."""


def warn_no_events(path, fmt_name: str) -> None:
    warnings.warn(
        f"{path}: decoded 0 events from a non-empty {fmt_name} file; check it is the recording you meant",
        EmptyEventFileWarning, stacklevel=3,
    )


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
    except BaseException as exc:  # decoders raise RuntimeError, TypeError, OSError, ValueError, panics...
        if not is_decoder_failure(exc):
            raise
        raise EventFormatError(
            path,
            f"{library} could not decode the file ({type(exc).__name__}: {short_reason(exc)}); "
            "it is corrupt or not this format",
        ) from exc


def is_decoder_failure(exc: BaseException) -> bool:
    """Whether ``exc`` is a decoder failing on the file, not the user or the machine stopping us.

    The Rust decoders (aedat, faery) raise a panic as ``pyo3_runtime.PanicException``, which
    derives from BaseException so that ``except Exception`` does not hide it; on a damaged
    file it is still the file's fault.
    """
    if isinstance(exc, (MemoryError, KeyboardInterrupt, SystemExit, GeneratorExit)):
        return False
    return isinstance(exc, Exception) or type(exc).__name__ == "PanicException"


def short_reason(exc: BaseException, limit: int = 200) -> str:
    """An exception's text on one line, cut to ``limit`` characters (library messages can be huge)."""
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[:limit] + "..."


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


def stream_from_array(events, width, height, *, sort: bool, source) -> EventStream:
    """A validated stream of a structured array, or of a dict of arrays, with fields ``x, y, t, p``."""
    return EventStream.from_arrays(
        events["x"], events["y"], events["t"], events["p"], width, height, sort=sort, source=source
    )


def complete_sensor_size(width, height, field_chunks) -> tuple[int, int]:
    """``(width, height)`` with each one not given found as the largest coordinate + 1, in one pass
    over ``field_chunks()`` (dicts with ``x`` and ``y`` arrays), as a whole-file read infers it."""
    if width is not None and height is not None:
        return width, height
    found_width = found_height = 0
    for fields in field_chunks():
        if len(fields["x"]):
            found_width = max(found_width, int(fields["x"].max()) + 1)
            found_height = max(found_height, int(fields["y"].max()) + 1)
    return (found_width if width is None else width), (found_height if height is None else height)


def streams_from_fields(path, field_chunks, width, height) -> Iterator[EventStream]:
    """One validated :class:`EventStream` per chunk of ``x, y, t, p`` fields; one empty stream if there is none."""
    empty = True
    for fields in field_chunks:
        empty = False
        yield stream_from_array(fields, width, height, sort=False, source=path)
    if empty:
        yield EventStream.empty(width or 0, height or 0)
