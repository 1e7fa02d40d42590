"""Result files: writing ours, finding and reading anyone's.

Layouts read, for a tracker folder ``T`` and a sequence ``S``:

* ``T/S.txt``: ours, got10k's ``ExperimentOTB`` and pysot's OPE datasets (OTB, UAV123, LaSOT);
  times in ``T/S_time.txt`` (ours) or ``T/times/S_time.txt`` (got10k);
* ``T/S/S_001.txt``: got10k's ``ExperimentGOT10k`` and pysot's GOT-10k; times in ``T/S/S_time.txt``;
* a file named like ``S.txt`` but for case (pysot's OTB results use ``basketball.txt`` for
  ``Basketball``).

Boxes are ``x,y,w,h`` rows separated by commas, tabs or spaces.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from siamevent.data.sequence import read_boxes, write_boxes
from siamevent.errors import SiamEventError
from siamevent.io_utils import atomic_write_text

#: decimals of the boxes we write (got10k writes ``%.3f``); scores are taken from the file
BOX_DECIMALS = 3
TIME_DECIMALS = 6


def write_result_boxes(path, boxes) -> None:
    write_boxes(path, boxes, BOX_DECIMALS)


def write_times(path, seconds, decimals: int = TIME_DECIMALS) -> None:
    atomic_write_text(path, "".join(f"{t:.{decimals}f}\n" for t in np.asarray(seconds, dtype=np.float64)))


def read_times(path) -> np.ndarray:
    try:
        return np.loadtxt(path, dtype=np.float64, ndmin=1, delimiter=None)
    except ValueError as exc:
        raise SiamEventError(f"{path}: not one time in seconds per line ({exc})") from exc


def find_result(tracker_dir: Path, sequence: str) -> tuple[Path, Path | None] | None:
    """``(boxes file, time file or None)`` of ``sequence`` in any layout read, or None."""
    tracker_dir = Path(tracker_dir)
    flat = tracker_dir / f"{sequence}.txt"
    if flat.is_file():
        return flat, _first_file(tracker_dir / f"{sequence}_time.txt", tracker_dir / "times" / f"{sequence}_time.txt")
    nested = tracker_dir / sequence / f"{sequence}_001.txt"
    if nested.is_file():
        return nested, _first_file(tracker_dir / sequence / f"{sequence}_time.txt")
    if tracker_dir.is_dir():
        wanted = f"{sequence}.txt".lower()
        for entry in sorted(tracker_dir.iterdir()):
            if entry.is_file() and entry.name.lower() == wanted:
                return entry, _first_file(tracker_dir / f"{entry.stem}_time.txt",
                                          tracker_dir / "times" / f"{entry.stem}_time.txt")
    return None


def _first_file(*paths: Path) -> Path | None:
    return next((p for p in paths if p.is_file()), None)


def read_result(tracker_dir: Path, sequence: str, num_rows: int, box_origin: int = 0):
    """``(boxes 0-based, seconds per row or None)`` of one sequence; SiamEventError when missing or
    not one row per GT row."""
    found = find_result(tracker_dir, sequence)
    if found is None:
        raise SiamEventError(f"{sequence}: no result file in {tracker_dir} "
                             f"(looked for {sequence}.txt and {sequence}/{sequence}_001.txt)")
    boxes_path, time_path = found
    boxes = read_boxes(boxes_path)
    if len(boxes) != num_rows:
        raise SiamEventError(f"{boxes_path}: {len(boxes)} rows where the GT has {num_rows}; "
                             "a result has one box per GT row")
    boxes[:, :2] -= box_origin
    times = read_times(time_path) if time_path is not None else None
    if times is not None and len(times) != num_rows:
        raise SiamEventError(f"{time_path}: {len(times)} rows where the GT has {num_rows}")
    return boxes, times


def move_aside(path: Path) -> Path:
    """Rename ``path`` to ``NAME.moved`` (``NAME.moved.2``, ... when taken) and return the new path."""
    target = path.with_name(path.name + ".moved")
    count = 1
    while target.exists():
        count += 1
        target = path.with_name(f"{path.name}.moved.{count}")
    path.rename(target)
    return target
