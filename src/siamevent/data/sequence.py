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
import warnings
from collections.abc import Iterator
from functools import cached_property
from pathlib import Path

import numpy as np

from siamevent.errors import SequenceError, quote
from siamevent.io_utils import atomic_write_text, give_plain_permissions

EVENTS_FILE = "events.h5"
#: optional file of a dataset directory: {"train": [names], "val": [names], ...}
SPLITS_FILE = "splits.json"
GT_FILE = "groundtruth_rect.txt"
TIMESTAMPS_FILE = "timestamps.txt"
META_FILE = "meta.json"
FRAMES_DIR = "frames"
FRAME_TIMESTAMPS_FILE = "frame_timestamps.txt"
#: the files of a sequence directory that its readers read (outputs must not replace them)
SEQUENCE_FILES = (EVENTS_FILE, GT_FILE, TIMESTAMPS_FILE, META_FILE, FRAME_TIMESTAMPS_FILE)


def blur_dir_name(n: int) -> str:
    return f"blur_{int(n)}"


def read_boxes(path: str | os.PathLike) -> np.ndarray:
    """Read ``x,y,w,h`` rows (comma, tab or space separated; NaN allowed) into an (N, 4) array."""
    path = Path(path)
    if not path.is_file():
        raise SequenceError(f"{path}: box file not found")
    rows = []
    for lineno, line in enumerate(_read_text(path).splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        parts = line.replace(",", " ").replace("\t", " ").split()
        try:
            values = [float(v) for v in parts]
        except ValueError as exc:
            raise SequenceError(f"{path}:{lineno}: non-numeric box value in {quote(line)}") from exc
        if len(values) != 4:
            raise SequenceError(f"{path}:{lineno}: expected 4 values x,y,w,h, got {len(values)}")
        rows.append(values)
    if not rows:
        raise SequenceError(f"{path}: no boxes in file")
    return np.array(rows, dtype=np.float64)


def format_boxes(boxes, decimals: int = 2) -> str:
    """``x,y,w,h`` rows, one a line, with ``decimals`` decimals (``nan`` where a value is not finite)."""
    rows = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return "".join(",".join("nan" if not np.isfinite(v) else f"{v:.{decimals}f}" for v in row) + "\n"
                   for row in rows)


def write_boxes(path: str | os.PathLike, boxes, decimals: int = 2) -> None:
    atomic_write_text(path, format_boxes(boxes, decimals) or "\n")


def read_timestamps_us(path: str | os.PathLike) -> np.ndarray:
    """Integer microseconds, one per line, strictly increasing."""
    path = Path(path)
    if not path.is_file():
        raise SequenceError(f"{path}: timestamp file not found")
    values, line_numbers = [], []
    for lineno, line in enumerate(_read_text(path).splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        try:
            value = float(line.split(",")[0].split()[0])
        except ValueError as exc:
            raise SequenceError(f"{path}:{lineno}: non-numeric timestamp {quote(line)}; expected integer us") from exc
        if not np.isfinite(value):
            raise SequenceError(f"{path}:{lineno}: non-finite timestamp {quote(line)}; expected integer us")
        if abs(value) >= 2.0**63:
            raise SequenceError(
                f"{path}:{lineno}: timestamp {value:g} us is beyond the int64 range (+-9.2e18 us); expected integer us"
            )
        values.append(int(round(value)))
        line_numbers.append(lineno)
    if not values:
        raise SequenceError(f"{path}: no timestamps in file; expected one integer time in us per line")
    ts = np.array(values, dtype=np.int64)
    if len(ts) > 1 and np.any(np.diff(ts) <= 0):
        bad = int(np.flatnonzero(np.diff(ts) <= 0)[0]) + 1
        # name the file's own line: blank lines are skipped, so the value index is not the line
        raise SequenceError(
            f"{path}:{line_numbers[bad]}: timestamps must increase ({ts[bad - 1]} -> {ts[bad]} us)"
        )
    return ts


class TimestampsOutsideWarning(UserWarning):
    """Some timestamps given for a recording lie before its first event or after its last."""


def check_timestamps_in_recording(timestamps_us, t_first: int | None, t_last: int | None,
                                  timestamps_path, recording) -> None:
    """Refuse timestamps whose windows all miss the recording's events ``[t_first, t_last]`` (every
    box would be the init box), and warn when some do; ``t_first`` None is a recording with no events.

    Row ``k``'s window is ``(t_{k-1}, t_k]``: it misses the events when it ends before the first
    or starts at or after the last. An init time before the first event is not counted: the
    template then waits for the first window that shows the target.
    """
    ts = np.asarray(timestamps_us, dtype=np.int64)
    given = f"{timestamps_path}: its {len(ts)} timestamp(s) ({ts[0]} to {ts[-1]} us)"
    if t_first is None:
        raise SequenceError(f"{given} cannot be tracked: {recording} holds no events")
    span = f"{recording} spans {t_first} to {t_last} us"
    misses = np.concatenate([[ts[0] > t_last], (ts[1:] < t_first) | (ts[:-1] >= t_last)])
    if misses[1:].all() if len(ts) > 1 else (ts[0] < t_first or misses[0]):
        raise SequenceError(f"{given} all lie outside the recording ({span}); times are in the events' "
                            "own clock, in us: shift them into its span")
    if misses.any():
        warnings.warn(f"{given}: {int(misses.sum())} of them lie outside the recording ({span}); no events "
                      "reach them, so the box holds still over them", TimestampsOutsideWarning, stacklevel=2)


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SequenceError(f"{path}: not a text file (byte {exc.start} is not UTF-8); check the path") from exc


def write_timestamps_us(path: str | os.PathLike, timestamps) -> None:
    atomic_write_text(path, "".join(f"{int(t)}\n" for t in np.asarray(timestamps, dtype=np.int64)))


def read_images(paths) -> Iterator[np.ndarray]:
    """Yield each image of ``paths`` as BGR uint8 (OpenCV order), refusing one OpenCV cannot read."""
    import cv2

    for path in paths:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise SequenceError(f"{path}: unreadable image")
        yield image


def init_box_of(groundtruth: np.ndarray, width: int, height: int, where) -> np.ndarray:
    """The first GT row as the init box, refused (naming the GT file ``where``) when it is NaN,
    has no area or misses the ``width`` x ``height`` sensor."""
    from siamevent.geometry import misses_sensor

    box = groundtruth[0]
    if not np.all(np.isfinite(box)):
        raise SequenceError(f"{where}: the first GT row (the init box) is NaN")
    x, y, w, h = (float(v) for v in box)
    if w <= 0 or h <= 0:
        raise SequenceError(
            f"{where}: the first GT row (the init box) needs a positive width and height, got w={w:g}, h={h:g}"
        )
    if misses_sensor(box, width, height):
        raise SequenceError(
            f"{where}: the first GT row (the init box) {x:g},{y:g},{w:g},{h:g} lies wholly outside the "
            f"{width}x{height} sensor; x,y is the top-left corner, 0-based"
        )
    return box


class Sequence:
    """A sequence directory, loaded lazily. Events are read on first use and cached."""

    def __init__(self, path: str | os.PathLike, *, stream_events: bool = False):
        self.path = Path(path)
        #: events() returns a windowed reader (siamevent.events.streamed) instead of the whole
        #: stream: trackers read only their windows, so memory stays bounded on any file size
        self.stream_events = stream_events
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
        return init_box_of(self.groundtruth, self.width, self.height, self.path / GT_FILE)

    @property
    def events_path(self) -> Path:
        return self.path / EVENTS_FILE

    def events(self):
        """The whole event stream (cached), read from ``events.h5``; with ``stream_events``
        a windowed reader of it (:meth:`event_source`)."""
        if self._events is None:
            if self.stream_events:
                self._events = self.event_source()
            else:
                from siamevent.events.io import read_events

                self._events = read_events(self.events_path)
        return self._events

    def event_source(self):
        """A new windowed reader of ``events.h5`` (:func:`siamevent.events.streamed.open_event_source`)."""
        from siamevent.events.streamed import open_event_source

        return open_event_source(self.events_path)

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
        return read_images(self.frame_paths(kind))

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
        With ``overwrite`` an existing *sequence* is replaced (anything else is refused):
        the old directory is renamed aside, the new one renamed in, then the old one
        deleted, so a process killed at any moment leaves the old sequence or the new
        one whole at ``path`` (see :func:`recover_replaced` for the moment between the renames).
        """
        from siamevent.events.io import write_events

        path = Path(path)
        recover_replaced(path)
        check_replaceable(path, overwrite)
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
            replace_directory(tmp, path)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)
        return cls(path)


#: infix of the folder an old sequence is renamed to while its replacement is renamed in
REPLACED_INFIX = ".replaced."


def _replaced_dirs(path: Path) -> list[Path]:
    import glob

    if not path.parent.is_dir():
        return []
    pattern = f".{glob.escape(path.name)}{REPLACED_INFIX}*"
    return sorted((d for d in path.parent.glob(pattern) if d.is_dir()), key=lambda d: d.stat().st_mtime)


def replace_directory(new: Path, path: Path) -> None:
    """Put directory ``new`` at ``path``; an existing ``path`` is renamed aside first, deleted last.

    ``rmtree(path)`` then rename would leave, if killed half way, a half-deleted old
    directory that still looks like a sequence. Renames are atomic, so at every moment
    ``path`` is the old directory, nothing (the old one whole beside it, restored by
    :func:`recover_replaced`), or the new directory.
    """
    give_plain_permissions(new)
    if not path.exists():
        os.replace(new, path)
        return
    aside = Path(tempfile.mkdtemp(prefix=f".{path.name}{REPLACED_INFIX}", dir=path.parent))
    os.replace(path, aside)  # onto the empty folder mkdtemp made, which rename may replace
    os.replace(new, path)
    shutil.rmtree(aside, ignore_errors=True)


def recover_replaced(path: str | os.PathLike) -> list[Path]:
    """Finish a replacement that a killed process left half done; return what was restored or removed.

    If ``path`` is missing and an old copy was renamed aside, it is renamed back (the
    old sequence is whole). If ``path`` exists, the replacement was complete and the
    aside copies are deleted.
    """
    path = Path(path)
    asides = _replaced_dirs(path)
    handled = []
    if asides and not path.exists():
        newest = asides.pop()
        os.replace(newest, path)
        handled.append(newest)
    for aside in asides:
        shutil.rmtree(aside, ignore_errors=True)
        handled.append(aside)
    return handled


def is_replaceable_sequence(path: Path) -> bool:
    """True for a directory siamevent wrote as a sequence: events, GT, timestamps and meta.json.

    An OTB folder has ``groundtruth_rect.txt`` and often a ``meta.json`` too, so those
    two alone do not make a directory safe to delete.
    """
    return path.is_dir() and all((path / name).is_file() for name in (EVENTS_FILE, GT_FILE, TIMESTAMPS_FILE, META_FILE))


def check_replaceable(path: Path, overwrite: bool) -> None:
    """Refuse to touch ``path`` unless it is absent, an empty directory, or (with overwrite) a sequence."""
    if not path.exists() and not path.is_symlink():
        return
    if path.is_dir() and not path.is_symlink() and not any(path.iterdir()):
        return  # an empty folder holds nothing to lose
    if not overwrite:
        raise SequenceError(f"{path}: already exists; pass overwrite=True (CLI: --overwrite) to replace it")
    if path.is_symlink() or not path.is_dir():
        raise SequenceError(f"{path}: exists and is not a directory; overwrite replaces sequence directories only")
    if not is_replaceable_sequence(path):
        found = sorted(p.name for p in path.iterdir())[:5]
        raise SequenceError(
            f"{path}: is not a siamevent sequence (it lacks one of {EVENTS_FILE}, {GT_FILE}, {TIMESTAMPS_FILE}, "
            f"{META_FILE}; it holds {found}...), so overwrite will not delete it; choose another output path"
        )


def remove_stale_staging(out_dir: Path, names: set[str]) -> list[Path]:
    """Delete the staging folders a killed run left beside ``out_dir/NAME`` for each of ``names``."""
    removed = []
    if not out_dir.is_dir():
        return removed
    for entry in out_dir.iterdir():
        if not (entry.is_dir() and entry.name.startswith(".")):
            continue
        stem = entry.name[1:]
        for name in names:
            # simulate_to_sequence stages in ".NAME.staging.XXXX", Sequence.create in ".NAME.XXXXXXXX".
            if stem.startswith(name + ".") and (stem[len(name) + 1:].startswith("staging.") or "." not in stem[len(name) + 1:]):
                shutil.rmtree(entry, ignore_errors=True)
                removed.append(entry)
                break
    return removed



def read_split(dataset_dir: str | os.PathLike, split: str) -> list[str]:
    """The sequence names of ``split`` in ``dataset_dir/splits.json`` (``{"train": [...], "val": [...]}``)."""
    path = Path(dataset_dir) / SPLITS_FILE
    if not path.is_file():
        raise SequenceError(f"{path}: not found; a split needs a {SPLITS_FILE} naming the sequences of each split")
    try:
        splits = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SequenceError(f"{path}: unreadable JSON ({exc}); fix or remove it") from exc
    if not isinstance(splits, dict) or split not in splits or not isinstance(splits[split], list):
        known = sorted(splits) if isinstance(splits, dict) else []
        raise SequenceError(f"{path}: no split {split!r}; the file has {known}")
    return [str(name) for name in splits[split]]


def is_sequence_dir(path: str | os.PathLike) -> bool:
    path = Path(path)
    return (path / GT_FILE).is_file() and (path / META_FILE).is_file()


def is_project_dataset(path: str | os.PathLike) -> bool:
    """True for a directory of siamevent sequence directories (one holds events.h5 or timestamps.txt
    besides GT and meta.json); an OTB folder may have GT and meta.json, never those."""
    path = Path(path)
    if not path.is_dir():
        return False
    return any(child.is_dir() and is_sequence_dir(child)
               and ((child / EVENTS_FILE).is_file() or (child / TIMESTAMPS_FILE).is_file())
               for child in path.iterdir())


class Dataset:
    """A directory of sequence directories, sorted by name."""

    def __init__(self, path: str | os.PathLike, split: str | None = None):
        self.path = Path(path)
        if not self.path.is_dir():
            raise SequenceError(f"{self.path}: dataset directory not found")
        self.sequence_dirs = sorted(p for p in self.path.iterdir() if p.is_dir() and is_sequence_dir(p))
        if not self.sequence_dirs:
            raise SequenceError(f"{self.path}: holds no sequence directories (none has {GT_FILE} and {META_FILE})")
        self.split = split
        if split is not None:
            names = read_split(self.path, split)
            missing = sorted(set(names) - {p.name for p in self.sequence_dirs})
            if missing:
                raise SequenceError(
                    f"{self.path / SPLITS_FILE}: split {split!r} names sequences that are not here: "
                    f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}; simulate them first"
                )
            self.sequence_dirs = [p for p in self.sequence_dirs if p.name in set(names)]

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
