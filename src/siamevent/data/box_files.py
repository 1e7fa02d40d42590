"""Box files with more than ``x,y,w,h``: the time of each row and the tracker's confidence.

``siamevent track --with-times --with-confidence`` writes ``t_us,x,y,w,h,confidence`` rows
under a ``# t_us,x,y,w,h,confidence`` header (the columns present); without either flag the
file stays plain ``x,y,w,h`` (:func:`siamevent.data.sequence.write_boxes`). :func:`read_box_file`
reads both kinds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from siamevent.errors import SequenceError

BOX_COLUMNS = ("x", "y", "w", "h")


@dataclass(frozen=True)
class BoxColumns:
    """The columns of a box file: ``x,y,w,h`` (the default), with ``t_us`` first (``with_times``)
    and/or ``confidence`` last (``with_confidence``). With either, a ``#`` header names the
    columns and values have 3 decimals (confidence 4, ``nan`` where there is none)."""

    with_times: bool = False
    with_confidence: bool = False

    def write(self, path: str | os.PathLike, timestamps_us, boxes, confidence) -> None:
        from siamevent.data.sequence import format_boxes, write_boxes
        from siamevent.io_utils import atomic_write_text

        if not (self.with_times or self.with_confidence):
            write_boxes(path, boxes)
            return
        names = ["t_us"] * self.with_times + list(BOX_COLUMNS) + ["confidence"] * self.with_confidence
        lines = ["# " + ",".join(names)]
        for t_us, box, value in zip(timestamps_us, format_boxes(boxes, 3).splitlines(), confidence):
            row = [box]
            if self.with_times:
                row.insert(0, str(int(t_us)))
            if self.with_confidence:
                row.append(f"{value:.4f}" if np.isfinite(value) else "nan")
            lines.append(",".join(row))
        atomic_write_text(path, "\n".join(lines) + "\n")


def read_box_file(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """``(boxes, timestamps_us or None)`` of a plain ``x,y,w,h`` file or of one with a ``#`` header
    naming its columns (``t_us`` optional, ``x,y,w,h`` required, others ignored)."""
    from siamevent.data.sequence import read_boxes

    path = Path(path)
    if not path.is_file():
        raise SequenceError(f"{path}: box file not found")
    with open(path, encoding="utf-8", errors="replace") as handle:
        first = handle.readline().strip()
    if not first.startswith("#"):
        return read_boxes(path), None
    names = [name.strip() for name in first.lstrip("#").split(",")]
    if not set(BOX_COLUMNS) <= set(names):
        raise SequenceError(f"{path}: the header names {', '.join(names)}; a box file needs x, y, w and h")
    try:
        table = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    except ValueError as exc:
        raise SequenceError(f"{path}: expected numeric rows {','.join(names)}: {str(exc)[:120]}") from None
    if table.shape[1] != len(names) or not len(table):
        raise SequenceError(f"{path}: expected rows of {len(names)} values ({','.join(names)}), got {table.shape}")
    boxes = table[:, [names.index(name) for name in BOX_COLUMNS]]
    timestamps = np.rint(table[:, names.index("t_us")]).astype(np.int64) if "t_us" in names else None
    return boxes, timestamps
