"""Prophesee EVT 2.0 / EVT 3.0 ``.raw`` and ``.dat`` files through ``expelliarmus``.

The encoding of a ``.raw`` file comes from its ``% evt 2.0`` / ``% evt 3.0`` (or
``% format EVT3;...``) header line. The sensor size comes, in order of preference,
from the caller, a ``% geometry WxH`` / ``% format ...;width=W;height=H`` /
``% Width`` + ``% Height`` header line, the sensor generation named by
``% plugin_name`` / ``% sensor_generation``, and finally the largest coordinate + 1.
A file cut off mid-word decodes its complete words, with a warning.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from siamevent.errors import EventFormatError
from siamevent.events.container import EventStream
from siamevent.events.formats.common import (
    LibraryMessageWarning,
    import_optional,
    library_errors,
    native_output,
    stream_from_array,
    warn_truncated,
)

# Sensor generations whose resolution is fixed: Gen3 / Gen3.1 VGA, Gen4 / Gen4.1 HD (IMX636 is Gen4.1).
GENERATION_SIZES = (
    (re.compile(r"gen3|(?<![\d.])3\.[01]?\b"), (640, 480)),
    (re.compile(r"gen4|imx636|(?<![\d.])4\.[01]?\b"), (1280, 720)),
)
WORD_BYTES = {"evt2": 4, "evt3": 2}
DAT_EVENT_BYTES = 8


@dataclass(frozen=True)
class PropheseeHeader:
    data_offset: int
    fields: dict[str, str]
    encoding: str | None
    width: int | None
    height: int | None


def _header_fields(path) -> tuple[int, dict[str, str]]:
    fields: dict[str, str] = {}
    offset = 0
    with open(path, "rb") as handle:
        while True:
            line = handle.readline()
            if not line.startswith(b"%"):
                break
            offset += len(line)
            text = line[1:].decode("ascii", "replace").strip()
            if text == "end":
                break
            key, _, value = text.partition(" ")
            fields[key.lower()] = value.strip()
    return offset, fields


def _size_from_fields(fields: dict[str, str]) -> tuple[int | None, int | None]:
    if "geometry" in fields:
        match = re.fullmatch(r"(\d+)\s*x\s*(\d+)", fields["geometry"])
        if match:
            return int(match[1]), int(match[2])
    if "format" in fields:
        options = dict(part.split("=", 1) for part in fields["format"].split(";") if "=" in part)
        if "width" in options and "height" in options:
            return int(options["width"]), int(options["height"])
    if "width" in fields and "height" in fields:
        return int(fields["width"]), int(fields["height"])
    generation = " ".join(fields.get(key, "") for key in ("plugin_name", "sensor_generation")).lower()
    for pattern, size in GENERATION_SIZES:
        if pattern.search(generation):
            return size
    return None, None


def _encoding_from_fields(fields: dict[str, str]) -> str | None:
    if "evt" in fields:
        version = fields["evt"].strip()
        return {"2.0": "evt2", "2": "evt2", "3.0": "evt3", "3": "evt3"}.get(version, f"evt{version}")
    if "format" in fields:
        name = fields["format"].split(";")[0].strip().upper()
        return {"EVT2": "evt2", "EVT3": "evt3"}.get(name, name.lower())
    return None


def parse_header(path) -> PropheseeHeader:
    offset, fields = _header_fields(path)
    width, height = _size_from_fields(fields)
    return PropheseeHeader(offset, fields, _encoding_from_fields(fields), width, height)


def _raw_encoding(path, header: PropheseeHeader) -> str:
    if header.encoding is None:
        raise EventFormatError(
            path,
            "no '% evt 2.0' / '% evt 3.0' header line, so the EVT encoding is unknown; "
            "a Prophesee .raw file starts with '%' header lines (re-export it with Metavision)",
        )
    if header.encoding not in WORD_BYTES:
        raise EventFormatError(
            path, f"EVT encoding '{header.encoding}' is not supported; only EVT 2.0 and EVT 3.0 are"
        )
    return header.encoding


def _check_payload(path, header: PropheseeHeader, encoding: str) -> int:
    """Return the payload size in bytes, warning when it ends mid-record."""
    payload = os.path.getsize(path) - header.data_offset
    if encoding == "dat":
        if payload < 2:
            raise EventFormatError(path, "DAT file ends inside its header (no event type/size bytes)")
        with open(path, "rb") as handle:
            handle.seek(header.data_offset)
            event_type, event_size = handle.read(2)
        if event_size != DAT_EVENT_BYTES:
            raise EventFormatError(
                path, f"DAT event size is {event_size} bytes, expected {DAT_EVENT_BYTES} (type {event_type})"
            )
        tail = (payload - 2) % DAT_EVENT_BYTES
        payload -= 2
        unit = f"{DAT_EVENT_BYTES}-byte event"
    else:
        tail = payload % WORD_BYTES[encoding]
        unit = f"{WORD_BYTES[encoding]}-byte word"
    if tail:
        warn_truncated(path, f"{tail} trailing bytes do not form a full {unit}")
    return payload - tail


def _resolve_size(header: PropheseeHeader, width, height) -> tuple[int | None, int | None]:
    return (width or header.width, height or header.height)


def _read_whole(path, encoding: str, width, height, sort: bool) -> EventStream:
    header = parse_header(path)
    if _check_payload(path, header, encoding) == 0:
        width, height = _resolve_size(header, width, height)
        return EventStream.empty(width or 0, height or 0)
    expelliarmus = import_optional("expelliarmus", "prophesee", path, f"Prophesee {encoding.upper()}")
    with _library_path(path, encoding) as readable, library_errors(path, f"expelliarmus ({encoding})"), \
            native_output() as printed:
        events = expelliarmus.Wizard(encoding=encoding).read(readable)
    if events is None or _reports_corruption(printed.text):
        # expelliarmus signals an undecodable word by printing "ERROR: ..." and returning nothing
        raise EventFormatError(path, _corrupt_message(encoding, printed.one_line, None))
    _warn_printed(path, encoding, printed.one_line)
    width, height = _resolve_size(header, width, height)
    return stream_from_array(events, width, height, sort=sort, source=path)


def read_prophesee_raw(path, *, width=None, height=None, sort=False) -> EventStream:
    return _read_whole(path, _raw_encoding(path, parse_header(path)), width, height, sort)


def read_prophesee_dat(path, *, width=None, height=None, sort=False) -> EventStream:
    return _read_whole(path, "dat", width, height, sort)


@contextlib.contextmanager
def _library_path(path, encoding: str) -> Iterator[str]:
    """A path expelliarmus accepts: it insists on a lower-case ``.raw`` / ``.dat`` name.

    It resolves symlinks before checking, so a file named ``REC.RAW`` is given to it as a
    hard link ``events.raw`` in a temporary folder (or beside the file, where the
    temporary folder is on another file system), and copied only where neither works.
    """
    wanted = ".dat" if encoding == "dat" else ".raw"
    if Path(path).suffix == wanted:
        yield os.fspath(path)
        return
    source = Path(path).resolve()
    with tempfile.TemporaryDirectory(prefix="siamevent-") as folder:
        link = Path(folder) / f"events{wanted}"
        try:
            os.link(source, link)
        except OSError:
            beside = source.parent / f".{source.stem}.siamevent-{os.getpid()}{wanted}"
            try:
                os.link(source, beside)
            except OSError:
                import shutil

                shutil.copyfile(source, link)
            else:
                try:
                    yield os.fspath(beside)
                finally:
                    beside.unlink(missing_ok=True)
                return
        yield os.fspath(link)


def _reports_corruption(printed: str) -> bool:
    return "ERROR" in printed or "not recognised" in printed


def _corrupt_message(encoding: str, printed: str, events_before: int | None) -> str:
    where = "" if events_before is None else f" after {events_before:,} events"
    said = f": {printed}" if printed else ""
    return (
        f"corrupt {encoding.upper()} data{where} (expelliarmus{said}); the file is damaged, "
        "so no events are returned rather than a silently shortened stream"
    )


def _warn_printed(path, encoding: str, printed: str) -> None:
    if printed:
        warnings.warn(f"{path}: expelliarmus ({encoding}) printed: {printed}", LibraryMessageWarning, stacklevel=3)


def _chunks(path, encoding: str, chunk_size: int) -> Iterator[np.ndarray]:
    """expelliarmus's chunks; its chunk reader just stops at a corrupt word (printing
    "ERROR: ..." from C), so what it prints is captured and turned into an error."""
    expelliarmus = import_optional("expelliarmus", "prophesee", path, f"Prophesee {encoding.upper()}")
    with _library_path(path, encoding) as readable:
        yield from _wizard_chunks(path, readable, expelliarmus, encoding, chunk_size)


def _wizard_chunks(path, readable: str, expelliarmus, encoding: str, chunk_size: int) -> Iterator[np.ndarray]:
    with library_errors(path, f"expelliarmus ({encoding})"), native_output() as printed:
        wizard = expelliarmus.Wizard(encoding=encoding, fpath=readable, chunk_size=chunk_size)
        chunks = wizard.read_chunk()
    decoded = 0
    while True:
        with library_errors(path, f"expelliarmus ({encoding})"), native_output() as printed:
            chunk = next(chunks, StopIteration)
        if chunk is None or _reports_corruption(printed.text):
            raise EventFormatError(path, _corrupt_message(encoding, printed.one_line, decoded))
        _warn_printed(path, encoding, printed.one_line)
        if chunk is StopIteration:
            return
        if len(chunk):
            decoded += len(chunk)
            yield chunk


def _iter_chunks(path, encoding: str, chunk_size: int, width, height) -> Iterator[EventStream]:
    header = parse_header(path)
    if _check_payload(path, header, encoding) == 0:
        return
    width, height = _resolve_size(header, width, height)
    if width is None or height is None:
        # Every chunk must carry the same sensor size, so find it before yielding anything.
        max_x = max_y = -1
        for chunk in _chunks(path, encoding, chunk_size):
            max_x, max_y = max(max_x, int(chunk["x"].max())), max(max_y, int(chunk["y"].max()))
        width, height = width or max_x + 1, height or max_y + 1
    for chunk in _chunks(path, encoding, chunk_size):
        yield stream_from_array(chunk, width, height, sort=False, source=path)


def iter_prophesee_raw_chunks(path, chunk_size: int, *, width=None, height=None) -> Iterator[EventStream]:
    return _iter_chunks(path, _raw_encoding(path, parse_header(path)), chunk_size, width, height)


def iter_prophesee_dat_chunks(path, chunk_size: int, *, width=None, height=None) -> Iterator[EventStream]:
    return _iter_chunks(path, "dat", chunk_size, width, height)
