"""The sequence directory format and its loader.

A sequence directory holds::

    events.h5               events in siamevent's HDF5 (see siamevent.events.hdf5)
    groundtruth_rect.txt    x,y,w,h per row, 0-based pixels, comma-separated; NaN rows = out of view
    timestamps.txt          one integer time in us per GT row
    meta.json               {"width", "height", "source", "simulator": {...}, ...}
    frames/000000.png ...   optional: the original frames, one per GT row
    frame_timestamps.txt    optional: us per original frame
    blur_8/000000.png ...   optional: N-merged blurred frames, one per GT row (N = 8 here)

The time axis starts at 0 at the first input frame. A dataset is a directory of
sequence directories (any subdirectory that holds ``groundtruth_rect.txt``).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from functools import cached_property
from pathlib import Path

import numpy as np

from siamevent.errors import SequenceError
from siamevent.io_utils import atomic_write_text

EVENTS_FILE = "events.h5"
GT_FILE = "groundtruth_rect.txt"
TIMESTAMPS_FILE = "timestamps.txt"
META_FILE = "meta.json"
FRAMES_DIR = "frames"
FRAME_TIMESTAMPS_FILE = "frame_timestamps.txt"


def blur_dir_name(n: int) -> str:
    return f"blur_{int(n)}"


def read_boxes(path: str | os.PathLike) -> np.ndarray:
    """Read ``x,y,w,h`` rows (comma, tab or space separated; NaN allowed) into an (N, 4) array."""
    path = Path(path)
    if not path.is_file():
        raise SequenceError(f"{path}: box file not found")
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        parts = line.replace(",", " ").replace("\t", " ").split()
        try:
            values = [float(v) for v in parts]
        except ValueError as exc:
            raise SequenceError(f"{path}:{lineno}: non-numeric box value in {line!r}") from exc
        if len(values) != 4:
            raise SequenceError(f"{path}:{lineno}: expected 4 values x,y,w,h, got {len(values)}")
        rows.append(values)
    if not rows:
        raise SequenceError(f"{path}: no boxes in file")
    return np.array(rows, dtype=np.float64)


def write_boxes(path: str | os.PathLike, boxes) -> None:
    lines = []
    for box in np.asarray(boxes, dtype=np.float64).reshape(-1, 4):
        lines.append(",".join("nan" if not np.isfinite(v) else f"{v:.2f}" for v in box))
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_timestamps_us(path: str | os.PathLike) -> np.ndarray:
    """Integer microseconds, one per line, strictly increasing."""
    path = Path(path)
    if not path.is_file():
        raise SequenceError(f"{path}: timestamp file not found")
    values = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        try:
            value = float(line.split(",")[0].split()[0])
        except ValueError as exc:
            raise SequenceError(f"{path}:{lineno}: non-numeric timestamp {line!r}") from exc
        if not np.isfinite(value):
            raise SequenceError(f"{path}:{lineno}: non-finite timestamp {line!r}")
        values.append(int(round(value)))
    ts = np.array(values, dtype=np.int64)
    if len(ts) > 1 and np.any(np.diff(ts) <= 0):
        bad = int(np.flatnonzero(np.diff(ts) <= 0)[0]) + 1
        raise SequenceError(
            f"{path}:{bad + 1}: timestamps must increase ({ts[bad - 1]} -> {ts[bad]} us)"
        )
    return ts


def write_timestamps_us(path: str | os.PathLike, timestamps) -> None:
    atomic_write_text(path, "".join(f"{int(t)}\n" for t in np.asarray(timestamps, dtype=np.int64)))


class Sequence:
    """A sequence directory, loaded lazily. Events are read on first use and cached."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.is_dir():
            raise SequenceError(f"{self.path}: not a sequence directory")
        for required in (GT_FILE, TIMESTAMPS_FILE, META_FILE):
            if not (self.path / required).is_file():
                raise SequenceError(f"{self.path}: missing {required}")
        if len(self.timestamps_us) != len(self.groundtruth):
            raise SequenceError(
                f"{self.path}: {TIMESTAMPS_FILE} has {len(self.timestamps_us)} rows but "
                f"{GT_FILE} has {len(self.groundtruth)}; they must match one to one"
            )
        self._events = None

    def __repr__(self) -> str:
        return f"Sequence({str(self.path)!r})"

    @property
    def name(self) -> str:
        return self.path.name

    @cached_property
    def meta(self) -> dict:
        try:
            meta = json.loads((self.path / META_FILE).read_text())
        except json.JSONDecodeError as exc:
            raise SequenceError(f"{self.path / META_FILE}: invalid JSON: {exc}") from exc
        for key in ("width", "height"):
            if not isinstance(meta.get(key), int) or meta[key] <= 0:
                raise SequenceError(f"{self.path / META_FILE}: field '{key}' must be a positive integer")
        return meta

    @property
    def width(self) -> int:
        return self.meta["width"]

    @property
    def height(self) -> int:
        return self.meta["height"]

    @cached_property
    def groundtruth(self) -> np.ndarray:
        return read_boxes(self.path / GT_FILE)

    @cached_property
    def timestamps_us(self) -> np.ndarray:
        return read_timestamps_us(self.path / TIMESTAMPS_FILE)

    @property
    def init_box(self) -> np.ndarray:
        box = self.groundtruth[0]
        if not np.all(np.isfinite(box)):
            raise SequenceError(f"{self.path / GT_FILE}: the first GT row (the init box) is NaN")
        return box

    @property
    def events_path(self) -> Path:
        return self.path / EVENTS_FILE

    def events(self):
        """The whole event stream (cached). Reads ``events.h5``."""
        if self._events is None:
            from siamevent.events.io import read_events

            self._events = read_events(self.events_path)
        return self._events

    @property
    def has_frames(self) -> bool:
        return (self.path / FRAMES_DIR).is_dir()

    def frame_paths(self, kind: str = "frames") -> list[Path]:
        """Image paths aligned with GT rows. ``kind`` is ``frames`` or ``blur_N``."""
        folder = self.path / kind
        if not folder.is_dir():
            raise SequenceError(
                f"{self.path}: no '{kind}/' folder; frame trackers need a sequence simulated from video"
            )
        paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
        if len(paths) != len(self.groundtruth):
            raise SequenceError(
                f"{folder}: {len(paths)} images but {len(self.groundtruth)} GT rows"
            )
        return paths

    def frame_images(self, kind: str = "frames") -> Iterator[np.ndarray]:
        """Yield BGR uint8 images (OpenCV order) aligned with GT rows."""
        import cv2

        for path in self.frame_paths(kind):
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                raise SequenceError(f"{path}: unreadable image")
            yield image

    @classmethod
    def create(
        cls,
        path: str | os.PathLike,
        events,
        groundtruth,
        timestamps_us,
        meta: dict,
        *,
        overwrite: bool = False,
        extra_writer=None,
    ) -> "Sequence":
        """Write a sequence directory atomically (into a temp dir, then rename).

        ``extra_writer(tmp_dir)`` may add frames or blurred frames before the rename.
        """
        from siamevent.events.io import write_events

        path = Path(path)
        if path.exists() and not overwrite:
            raise SequenceError(f"{path}: already exists; pass overwrite=True (CLI: --overwrite)")
        gt = np.asarray(groundtruth, dtype=np.float64).reshape(-1, 4)
        ts = np.asarray(timestamps_us, dtype=np.int64)
        if len(gt) != len(ts):
            raise SequenceError(f"{path}: {len(gt)} GT rows but {len(ts)} timestamps")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
        try:
            meta = {**meta, "width": int(events.width), "height": int(events.height)}
            write_events(events, tmp / EVENTS_FILE)
            write_boxes(tmp / GT_FILE, gt)
            write_timestamps_us(tmp / TIMESTAMPS_FILE, ts)
            atomic_write_text(tmp / META_FILE, json.dumps(meta, indent=2) + "\n")
            if extra_writer is not None:
                extra_writer(tmp)
            if path.exists():
                shutil.rmtree(path)
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)
        return cls(path)


def is_sequence_dir(path: str | os.PathLike) -> bool:
    path = Path(path)
    return (path / GT_FILE).is_file() and (path / META_FILE).is_file()


class Dataset:
    """A directory of sequence directories, sorted by name."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.is_dir():
            raise SequenceError(f"{self.path}: dataset directory not found")
        self.sequence_dirs = sorted(p for p in self.path.iterdir() if p.is_dir() and is_sequence_dir(p))
        if not self.sequence_dirs:
            raise SequenceError(f"{self.path}: holds no sequence directories (none has {GT_FILE} and {META_FILE})")

    def __len__(self) -> int:
        return len(self.sequence_dirs)

    def __iter__(self) -> Iterator[Sequence]:
        return (Sequence(p) for p in self.sequence_dirs)

    def __getitem__(self, key: int | str) -> Sequence:
        if isinstance(key, str):
            for p in self.sequence_dirs:
                if p.name == key:
                    return Sequence(p)
            raise SequenceError(f"{self.path}: no sequence named {key!r}")
        return Sequence(self.sequence_dirs[key])

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.sequence_dirs]
