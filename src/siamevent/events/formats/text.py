"""Plain-text events, one per line: RPG's ``t x y p`` with ``t`` in seconds by default.

* ``columns`` names the column order, comma-separated, from ``x``, ``y``, ``t``, ``p``
  and ``_`` (skip that column), e.g. ``"x,y,p,t"`` or ``"t,x,y,p,_"``.
* ``t_unit`` is one of ``s``, ``ms``, ``us``, ``ns``; times become ``round(t * scale)`` µs.
* Values are separated by whitespace, or by commas if the first data line has one.
* ``#`` lines are comments. A comment may declare ``width=W height=H columns=... t_unit=...``
  (the writer here does), and a first line of column names (``t,x,y,p``,
  ``timestamp``, ``polarity``...) sets ``columns`` when the caller did not.
* A last line cut short (no final newline, too few values) is dropped with a warning.
* :func:`iter_text_chunks` streams the file: a first pass reads the header comments and
  counts the lines, then blocks of lines are parsed as they are read.

Seconds are parsed as float64, which is exact to the µs for times below 2**51 µs (71 years).
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from siamevent.errors import EventFormatError, quote
from siamevent.events.container import EventStream
from siamevent.events.formats.common import complete_sensor_size, streams_from_fields, warn_truncated
from siamevent.io_utils import atomic_path

TIME_UNIT_SCALE_TO_US = {"s": 1_000_000, "ms": 1_000, "us": 1, "ns": 1e-3}
DEFAULT_COLUMNS = ("t", "x", "y", "p")
DEFAULT_TIME_UNIT = "s"
COLUMN_ALIASES = {
    "x": "x", "y": "y", "t": "t", "p": "p", "_": "_",
    "ts": "t", "time": "t", "timestamp": "t", "timestamps": "t",
    "pol": "p", "polarity": "p", "on": "p",
}
#: data lines parsed per numpy.loadtxt call: bounds the parser's memory, not the result's
TEXT_BLOCK_LINES = 1_000_000
HEADER_KEY = re.compile(r"\b(width|height|columns|t_unit|num_events)\s*[=:]\s*([\w,]+)")


def parse_columns(spec: str | Sequence[str], *, source=None) -> tuple[str, ...]:
    """``"x,y,p,t"`` -> ``("x", "y", "p", "t")``; each of x, y, t, p exactly once, ``_`` skips."""
    names = [n.strip().lower() for n in (spec.split(",") if isinstance(spec, str) else spec)]
    unknown = [n for n in names if n not in COLUMN_ALIASES]
    if unknown:
        raise EventFormatError(
            source,
            f"columns {quote(spec if isinstance(spec, str) else ','.join(spec))}: unknown name(s) "
            f"{quote(', '.join(unknown))}; use x, y, t, p and _ (skip), e.g. 'x,y,p,t'",
        )
    names = [COLUMN_ALIASES[n] for n in names]
    for field in ("x", "y", "t", "p"):
        if names.count(field) != 1:
            raise EventFormatError(
                source,
                f"columns {quote(spec if isinstance(spec, str) else ','.join(spec))}: '{field}' must appear "
                f"exactly once (found {names.count(field)})",
            )
    return tuple(names)


def check_time_unit(t_unit: str, *, source=None) -> str:
    if t_unit not in TIME_UNIT_SCALE_TO_US:
        raise EventFormatError(
            source, f"t_unit {quote(t_unit)} is not one of {sorted(TIME_UNIT_SCALE_TO_US)}"
        )
    return t_unit


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _first_bad_line(data_lines, delimiter, expected: int) -> str:
    """Name the first line loadtxt choked on (only called on the error path)."""
    for lineno, line in data_lines:
        tokens = line.split(delimiter) if delimiter else line.split()
        if len(tokens) != expected:
            return f"line {lineno} has {len(tokens)} values, expected {expected}: {quote(line.strip())}"
        for token in tokens:
            if not _is_number(token.strip()):
                return f"line {lineno}: non-numeric value {quote(token.strip())} in {quote(line.strip())}"
    return "unparseable text"


def _declared_size(path, declared: dict[str, str], key: str) -> int | None:
    if key not in declared:
        return None
    if not declared[key].isdigit():
        raise EventFormatError(path, f"header comment declares {key}={quote(declared[key])}; it must be a whole number")
    return int(declared[key])


@dataclass(frozen=True)
class _TextLayout:
    """What a first pass over a text file finds: its layout, and the data lines to parse."""

    delimiter: str | None
    names: tuple[str, ...]
    unit: str
    width: int | None
    height: int | None
    #: line number of the first line of column names, skipped as data
    names_line: int | None
    #: line number of a last data line cut short, dropped with a warning
    dropped_line: int | None


def _lines(path) -> Iterator[tuple[int, str]]:
    """``(line number, stripped line)`` of every non-blank line, read as a stream."""
    try:
        with open(path, encoding="utf-8", newline=None) as handle:
            for lineno, line in enumerate(handle, 1):
                stripped = line.strip()
                if stripped:
                    yield lineno, stripped
    except UnicodeDecodeError as exc:
        raise EventFormatError(path, f"not a text file (a byte near {exc.start} of a block is not UTF-8); "
                                     "check the extension") from exc


def _tail(path, size: int = 4096) -> bytes:
    with open(path, "rb") as handle:
        handle.seek(0, 2)
        handle.seek(max(handle.tell() - size, 0))
        return handle.read()


def _scan(path, columns, t_unit, width, height) -> _TextLayout:
    """One pass over the file: header comments, delimiter, column names, the cut last line, the count."""
    declared: dict[str, str] = {}
    first = last = None
    count = 0
    for lineno, stripped in _lines(path):
        if stripped.startswith("#"):
            declared.update((k, v) for k, v in HEADER_KEY.findall(stripped) if k not in declared)
            continue
        if first is None:
            first = (lineno, stripped)
        last = (lineno, stripped)
        count += 1

    delimiter = "," if first is not None and "," in first[1] else None
    names_line = None
    if first is not None:
        first_tokens = [tok.strip() for tok in (first[1].split(delimiter) if delimiter else first[1].split())]
        if not any(_is_number(tok) for tok in first_tokens):
            if columns is None:
                columns = first_tokens
            names_line = first[0]
            count -= 1
    names = parse_columns(columns or declared.get("columns") or DEFAULT_COLUMNS, source=path)
    unit = check_time_unit(t_unit or declared.get("t_unit") or DEFAULT_TIME_UNIT, source=path)
    width = _declared_size(path, declared, "width") if width is None else width
    height = _declared_size(path, declared, "height") if height is None else height

    tail = _tail(path)
    ends_with_newline = tail.endswith((b"\n", b"\r"))
    last_line = tail.rstrip(b"\r\n").rsplit(b"\n", 1)[-1].strip()
    if tail and not ends_with_newline and last_line.startswith(b"#"):
        # our writer ends every line, its header too: a comment cut short is a cut file
        warn_truncated(path, "the file ends inside a comment line")
    dropped_line = None
    if count and not ends_with_newline and last[0] != names_line:
        values = len(last[1].split(delimiter) if delimiter else last[1].split())
        if values < len(names):
            warn_truncated(path, f"last line {last[0]} has {values} of {len(names)} values")
            dropped_line = last[0]
            count -= 1
    declared_count = _declared_size(path, declared, "num_events")
    if declared_count is not None and count != declared_count:
        # Our writer states the count, so a file cut at a line boundary (which leaves
        # only whole lines, even none) is noticed too.
        if count > declared_count:
            raise EventFormatError(
                path, f"holds {count:,} event lines but its header declares num_events={declared_count:,}"
            )
        warn_truncated(path, f"holds {count:,} of the {declared_count:,} events its header declares")
    return _TextLayout(delimiter, names, unit, width, height, names_line, dropped_line)


def _data_blocks(path, layout: _TextLayout, size: int) -> Iterator[list[tuple[int, str]]]:
    """The data lines in blocks of at most ``size``."""
    block: list[tuple[int, str]] = []
    for lineno, stripped in _lines(path):
        if stripped.startswith("#") or lineno in (layout.names_line, layout.dropped_line):
            continue
        block.append((lineno, stripped))
        if len(block) == size:
            yield block
            block = []
    if block:
        yield block


def _parse_block(path, data_lines: list[tuple[int, str]], layout: _TextLayout) -> dict[str, np.ndarray]:
    """The ``x, y, t, p`` fields (t in µs) of a block of data lines."""
    names = layout.names
    try:
        table = np.loadtxt([line for _, line in data_lines], delimiter=layout.delimiter, ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise EventFormatError(path, _first_bad_line(data_lines, layout.delimiter, len(names))) from exc
    if table.shape[1] != len(names):
        raise EventFormatError(
            path,
            f"lines have {table.shape[1]} values but the columns spec names {len(names)} ({','.join(names)}); "
            "pass columns (CLI: --columns), e.g. 't,x,y,p' or 't,x,y,p,_'",
        )
    finite = np.isfinite(table)
    if not finite.all():
        row, col = map(int, np.argwhere(~finite)[0])
        raise EventFormatError(
            path, f"line {data_lines[row][0]}: non-finite value {table[row, col]} in column '{names[col]}'"
        )
    fields = {name: table[:, i] for i, name in enumerate(names) if name != "_"}
    fields["t"] = np.rint(fields["t"] * TIME_UNIT_SCALE_TO_US[layout.unit])
    overflow = np.abs(fields["t"]) >= 2.0**63
    if overflow.any():
        row = int(np.flatnonzero(overflow)[0])
        raise EventFormatError(
            path,
            f"line {data_lines[row][0]}: time {table[row, names.index('t')]:g} {layout.unit} is beyond the int64 "
            "microsecond range (+-292,000 years); check the time column and --t-unit",
        )
    return fields


def read_text(
    path, *, columns=None, t_unit=None, width=None, height=None, sort=False
) -> EventStream:
    layout = _scan(path, columns, t_unit, width, height)
    blocks = [_parse_block(path, block, layout) for block in _data_blocks(path, layout, TEXT_BLOCK_LINES)]
    if not blocks:
        return EventStream.empty(layout.width or 0, layout.height or 0)
    fields = {name: np.concatenate([b[name] for b in blocks]) for name in ("x", "y", "t", "p")}
    return EventStream.from_arrays(**fields, width=layout.width, height=layout.height, sort=sort, source=path)


def iter_text_chunks(path, chunk_size: int, *, columns=None, t_unit=None, width=None,
                     height=None) -> Iterator[EventStream]:
    """Chunks of ``chunk_size`` events, parsed block by block from the file as a stream.

    Without a declared sensor size the file is parsed once more first, for its largest
    coordinates, so every chunk carries the size the whole-file read gives.
    """
    layout = _scan(path, columns, t_unit, width, height)

    def fields():
        return (_parse_block(path, block, layout) for block in _data_blocks(path, layout, chunk_size))

    width, height = complete_sensor_size(layout.width, layout.height, fields)
    yield from streams_from_fields(path, fields(), width, height)


def _format_time(t_us: int, unit: str) -> str:
    if unit == "us":
        return str(t_us)
    digits = {"s": 6, "ms": 3}[unit]
    sign = "-" if t_us < 0 else ""
    whole, frac = divmod(abs(t_us), 10**digits)
    return f"{sign}{whole}.{frac:0{digits}d}"


def write_text(stream: EventStream, path, *, t_unit: str = DEFAULT_TIME_UNIT, block: int = 100_000) -> None:
    """Write ``t x y p`` lines (exact decimal times) with a header naming the layout and sensor size."""
    if t_unit not in ("s", "ms", "us"):
        raise EventFormatError(path, f"t_unit {t_unit!r} cannot be written exactly; use s, ms or us")
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as handle:
        handle.write(
            f"# siamevent events: columns=t,x,y,p t_unit={t_unit} width={stream.width} height={stream.height} "
            f"num_events={len(stream)}\n"
        )
        events = stream.events
        for start in range(0, len(events), block):
            part = events[start:start + block]
            handle.writelines(
                f"{_format_time(t, t_unit)} {x} {y} {p}\n"
                for t, x, y, p in zip(part["t"].tolist(), part["x"].tolist(), part["y"].tolist(), part["p"].tolist())
            )
