"""The real RPG clip with five annotated objects -> five sequence directories.

Input: ``recording_dir/events.txt`` (RPG text, ``t[s] x y p``) and
``recording_dir/groundtruth/<object>.txt`` with rows ``t_us,x,y,w,h`` (every 10 ms).
Each object becomes one sequence directory holding the same events, its own
``groundtruth_rect.txt`` and ``timestamps.txt`` (the GT's ``t_us``).

**Box origin.** The GT files do not say whether boxes are 0- or 1-based. Read as
0-based, the box perimeters collect more events (the objects' edges) than read as
1-based: over every 4th GT row of the five objects, with events within +-20 ms,
2167 perimeter events at offset 0 against 1845 at offset -1 (the 1-based
conversion) and 1886 at +1. So boxes are taken as given (0-based); see
docs/evaluation.md.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from siamevent.data.sequence import Dataset, Sequence
from siamevent.errors import SequenceError

RPG_OBJECTS = ("head", "drone", "books", "monitor", "cup")
RPG_SENSOR_SIZE = (240, 180)
RPG_EVENTS_FILE = "events.txt"
RPG_GT_DIR = "groundtruth"


def read_rpg_groundtruth(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(timestamps_us, boxes)`` from a ``t_us,x,y,w,h`` file."""
    path = Path(path)
    if not path.is_file():
        raise SequenceError(f"{path}: ground-truth file not found")
    try:
        table = np.loadtxt(path, delimiter=",", ndmin=2)
    except ValueError as exc:
        raise SequenceError(f"{path}: expected numeric rows t_us,x,y,w,h: {exc}") from exc
    if table.shape[1] != 5 or len(table) == 0:
        raise SequenceError(f"{path}: expected rows of 5 values t_us,x,y,w,h, got shape {table.shape}")
    return np.rint(table[:, 0]).astype(np.int64), table[:, 1:].astype(np.float64)


def is_rpg_recording(path: str | os.PathLike) -> bool:
    """Whether ``path`` is an RPG recording folder: ``events.txt`` beside a ``groundtruth/`` folder."""
    path = Path(path)
    return (path / RPG_EVENTS_FILE).is_file() and (path / RPG_GT_DIR).is_dir()


def rpg_objects(recording_dir: str | os.PathLike) -> tuple[str, ...]:
    """The annotated objects of a recording: the names of its ``groundtruth/*.txt`` files, sorted."""
    return tuple(sorted(p.stem for p in (Path(recording_dir) / RPG_GT_DIR).glob("*.txt") if p.is_file()))


def rpg_object_groundtruth(recording_dir: str | os.PathLike, name: str | None) -> tuple[np.ndarray, np.ndarray]:
    """``(timestamps_us, boxes)`` of object ``name`` of a recording; a clear error naming the
    objects there when ``name`` is missing or unknown (CLI: --gt-name)."""
    objects = rpg_objects(recording_dir)
    if name is None or name not in objects:
        where = f"{recording_dir}: an RPG recording (events.txt + {RPG_GT_DIR}/)"
        choice = ", ".join(objects) if objects else f"none: {RPG_GT_DIR}/ holds no .txt files"
        problem = "pass --gt-name NAME for one object's ground truth" if name is None else f"has no object {name!r}"
        raise SequenceError(f"{where}; {problem} (objects: {choice}), or --init x,y,w,h with --every-ms")
    return read_rpg_groundtruth(Path(recording_dir) / RPG_GT_DIR / f"{name}.txt")


def build_rpg_dataset(recording_dir: str | os.PathLike, out_dir: str | os.PathLike, *,
                      objects: tuple[str, ...] | None = None, overwrite: bool = False) -> Dataset:
    """Write one sequence directory per annotated object under ``out_dir``; return the dataset."""
    from siamevent.events.io import read_events

    recording_dir, out_dir = Path(recording_dir), Path(out_dir)
    events_path = recording_dir / RPG_EVENTS_FILE
    if not events_path.is_file():
        raise SequenceError(f"{events_path}: not found; pass the RPG recording folder (events.txt + groundtruth/)")
    width, height = RPG_SENSOR_SIZE
    events = read_events(events_path, width=width, height=height)
    gt_dir = recording_dir / RPG_GT_DIR
    if objects is None:
        objects = tuple(name for name in RPG_OBJECTS if (gt_dir / f"{name}.txt").is_file())
    if not objects:
        raise SequenceError(f"{gt_dir}: no ground-truth files ({', '.join(RPG_OBJECTS)}.txt)")
    for name in objects:
        timestamps, boxes = read_rpg_groundtruth(gt_dir / f"{name}.txt")
        meta = {
            "source": str(recording_dir.resolve()),
            "object": name,
            "box_origin": "0-based (RPG annotation taken as given)",
            "recording": recording_dir.name,
        }
        Sequence.create(out_dir / name, events, boxes, timestamps, meta, overwrite=overwrite)
    return Dataset(out_dir)
