"""What every benchmark layout shares: the sequence class, the split folders and lists, GT and flag files.

A :class:`BenchmarkSequence` answers what the evaluation asks of a
:class:`~siamevent.data.sequence.Sequence` (``name``, ``path``, ``groundtruth``,
``timestamps_us``, ``init_box``, ``width`` / ``height``, ``events()``, ``has_frames``,
``frame_paths()``, ``frame_images()``), read from the benchmark's own files:

* GT rows are 0-based ``x, y, w, h``; rows the benchmark marks absent, and rows without a
  positive width and height, are NaN (out of view), as in a sequence directory;
* times are int64 µs with 0 at the first GT row (the recording's own clock shifted), so
  events, GT times and frames share one clock;
* events are read window by window from the raw file (:mod:`siamevent.events.streamed`),
  from a little before the run's first window on, never the whole file.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import cached_property
from pathlib import Path

import numpy as np

from siamevent.errors import SequenceError, quote

#: events a forward-only reader keeps before each window: covers the trackers' reach back
#: (siamevent's ``search_reach_us`` 300 ms, edge init, 20-30 ms template windows)
HISTORY_US = 1_000_000
#: how long before the end of a run's first window the events start (the template's and edge
#: init's windows, a tracker reading all events before its start)
PREROLL_US = 2_000_000
_INT64 = np.iinfo(np.int64)


class BenchmarkError(SequenceError):
    """A benchmark folder does not have the layout its format documents, or lacks what a tracker needs."""


class BenchmarkSequence:
    """One sequence of a benchmark, read in place. Subclasses give the GT rows' times."""

    #: the ``--format`` name
    format: str = ""

    def __init__(self, path: Path, groundtruth: np.ndarray, *, frame_files: list[Path] | None = None,
                 events_file: Path | None = None, events_read: dict | None = None,
                 sensor_size: tuple[int, int] | None = None, gt_file: Path | None = None):
        self.path = Path(path)
        self.groundtruth = np.asarray(groundtruth, dtype=np.float64).reshape(-1, 4)
        #: one image per GT row (the benchmark's APS / RGB frames), None where it has none
        self.frame_files = None if frame_files is None else tuple(frame_files)
        self.events_file = None if events_file is None else Path(events_file)
        self.events_read = dict(events_read or {})
        self._sensor_size = sensor_size
        self.gt_file = gt_file or self.path
        if self.frame_files is not None and len(self.frame_files) != len(self.groundtruth):
            raise BenchmarkError(f"{self.gt_file}: {len(self.groundtruth)} GT rows but {len(self.frame_files)} "
                                 f"frames in {self.frame_files[0].parent if self.frame_files else self.path}; "
                                 "there must be one per row")

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r})"

    @property
    def name(self) -> str:
        return self.path.name

    # ------------------------------------------------------------------ time
    def row_times_us(self) -> np.ndarray:
        """Absolute µs of each GT row on the recording's clock (int64)."""
        raise NotImplementedError

    @cached_property
    def _clock(self) -> tuple[int, np.ndarray]:
        absolute = np.asarray(self.row_times_us(), dtype=np.int64)
        if len(absolute) != len(self.groundtruth):
            raise BenchmarkError(f"{self.path}: {len(absolute)} row times for {len(self.groundtruth)} GT rows")
        if len(absolute) > 1 and np.any(np.diff(absolute) <= 0):
            bad = int(np.flatnonzero(np.diff(absolute) <= 0)[0]) + 1
            raise BenchmarkError(f"{self.path}: the time of GT row {bad} ({absolute[bad]} us) does not follow "
                                 f"row {bad - 1}'s ({absolute[bad - 1]} us)")
        return int(absolute[0]), absolute - absolute[0]

    @property
    def time_origin_us(self) -> int:
        """The recording-clock time of GT row 0, which is 0 on the sequence's clock."""
        return self._clock[0]

    @property
    def timestamps_us(self) -> np.ndarray:
        return self._clock[1]

    # ------------------------------------------------------------------ geometry
    @cached_property
    def sensor_size(self) -> tuple[int, int]:
        """``(width, height)``: given by the format, else the event file's, else the first frame's."""
        if self._sensor_size is not None:
            return self._sensor_size
        if self.events_file is not None and self.events_file.suffix.lower() == ".aedat4":
            from siamevent.events.formats.aedat4 import _open

            _, _, width, height = _open(self.events_file)
            if width and height:
                return int(width), int(height)
        if self.frame_files:
            from PIL import Image

            with Image.open(self.frame_files[0]) as image:
                return int(image.size[0]), int(image.size[1])
        raise BenchmarkError(f"{self.path}: no event file header and no frame gives the sensor size")

    @property
    def width(self) -> int:
        return self.sensor_size[0]

    @property
    def height(self) -> int:
        return self.sensor_size[1]

    @property
    def init_box(self) -> np.ndarray:
        from siamevent.data.sequence import init_box_of

        return init_box_of(self.groundtruth, self.width, self.height, self.gt_file)

    # ------------------------------------------------------------------ events
    def events(self):
        """A new forward-only windowed reader of the raw events on the sequence's clock.

        The file is read from :data:`PREROLL_US` before the end of the first window asked for
        (a run may start at any GT row): the events before are read past, never kept.
        """
        if self.events_file is None:
            raise BenchmarkError(
                f"{self.path}: no events ({self.format} holds frames and GT only); simulate first with "
                f"`siamevent simulate {self.path} --out SEQ_DIR` and evaluate the sequence directory"
            )
        from siamevent.events.streamed import open_event_source

        width, height = self.sensor_size

        def open_from(start_us: int):
            return open_event_source(self.events_file, history_us=HISTORY_US, start_us=start_us - PREROLL_US,
                                     width=width, height=height, **self.events_read)

        return ShiftedEventSource(open_from, self.time_origin_us, self.sensor_size,
                                  first_row_us=self.time_origin_us + int(self.timestamps_us[0]))

    def event_source(self):
        return self.events()

    # ------------------------------------------------------------------ frames
    @property
    def has_frames(self) -> bool:
        return self.frame_files is not None

    def frame_paths(self, kind: str = "frames") -> list[Path]:
        """The benchmark's own frames, one per GT row; ``kind`` must be ``frames`` (no blurred frames here)."""
        if kind != "frames":
            raise BenchmarkError(f"{self.path}: {self.format} has no '{kind}' images; the blurred-frame "
                                 "trackers need a sequence directory made by `siamevent simulate`")
        if self.frame_files is None:
            raise BenchmarkError(f"{self.path}: {self.format} holds no APS/RGB frames; frame trackers cannot run on it")
        return list(self.frame_files)

    def frame_images(self, kind: str = "frames") -> Iterator[np.ndarray]:
        """BGR uint8 images (OpenCV order), one per GT row."""
        from siamevent.data.sequence import read_images

        return read_images(self.frame_paths(kind))


class ShiftedEventSource:
    """A windowed event reader whose times are ``offset_us`` earlier than the file's.

    The reader ``open_from(t)`` is opened at the first request, with ``t`` the end of the window
    it asks for (the first GT row's time for a request by index or for the whole stream's extent).
    """

    def __init__(self, open_from, offset_us: int, sensor_size: tuple[int, int], *, first_row_us: int):
        self._open_from, self._source = open_from, None
        self._offset, self._first_row = int(offset_us), int(first_row_us)
        self.width, self.height = sensor_size

    @property
    def sensor_size(self) -> tuple[int, int]:
        return (self.width, self.height)

    def _reader(self, first_end_us: int | None = None):
        if self._source is None:
            self._source = self._open_from(self._first_row if first_end_us is None else first_end_us)
        return self._source

    def _on_file_clock(self, t_us: int) -> int:
        return int(min(max(int(t_us) + self._offset, _INT64.min), _INT64.max))

    def _shifted(self, events: np.ndarray) -> np.ndarray:
        events = events.copy()
        events["t"] -= self._offset
        return events

    def _stream(self, stream):
        from siamevent.events.container import EventStream

        return EventStream(self._shifted(stream.events), self.width, self.height)

    def search_time(self, t_us: int, side: str = "left") -> int:
        t = self._on_file_clock(t_us)
        return self._reader(t).search_time(t, side)

    def slice_time(self, t0: int, t1: int):
        t0, t1 = self._on_file_clock(t0), self._on_file_clock(t1)
        return self._stream(self._reader(t1).slice_time(t0, t1))

    def slice_time_right_closed(self, t0: int, t1: int):
        t0, t1 = self._on_file_clock(t0), self._on_file_clock(t1)
        return self._stream(self._reader(t1).slice_time_right_closed(t0, t1))

    @property
    def events(self):
        return _ShiftedIndex(self)

    def __len__(self) -> int:
        return len(self._reader())

    @property
    def t_first(self) -> int | None:
        t = self._reader().t_first
        return None if t is None else t - self._offset

    @property
    def t_last(self) -> int | None:
        t = self._reader().t_last
        return None if t is None else t - self._offset

    def close(self) -> None:
        if self._source is not None:
            self._source.close()


class _ShiftedIndex:
    def __init__(self, shifted: ShiftedEventSource):
        self._shifted = shifted

    def __len__(self) -> int:
        return len(self._shifted)

    def __getitem__(self, key) -> np.ndarray:
        return self._shifted._shifted(self._shifted._reader().events[key])


# ---------------------------------------------------------------------- folders and lists
def read_name_list(path: Path) -> list[str]:
    """Sequence names, one a line (blank lines and surrounding spaces ignored)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BenchmarkError(f"{path}: unreadable sequence list ({exc})") from exc
    return [line.strip() for line in text.splitlines() if line.strip()]


def sequence_folders(root: Path, split: str | None, *, splits: tuple[str, ...], is_sequence,
                     split_list=None, list_name: str | None = None) -> list[Path]:
    """The sequence folders to read, sorted by name.

    ``root`` is the benchmark (holding the ``splits`` folders) or one split's folder. A benchmark
    with split folders needs ``split``. The split's list (``split_list(root, split)``, else the
    folder's ``list_name`` file) restricts the folders to the names it lists.
    """
    root = Path(root)
    if not root.is_dir():
        raise BenchmarkError(f"{root}: dataset directory not found")
    present = [name for name in splits if (root / name).is_dir()]
    if split is not None and split not in splits:
        raise BenchmarkError(f"{root}: no split {split!r} in this benchmark; it has {', '.join(splits) or 'none'}")
    if present:
        if split is None:
            raise BenchmarkError(f"{root}: holds the splits {', '.join(present)}; pass --split "
                                 f"{present[-1]} (or give one split's folder as --dataset)")
        if split not in present:
            raise BenchmarkError(f"{root}: has no {split}/ folder (it has {', '.join(present)})")
        folder = root / split
    else:
        folder = root
    listed = split_list(root, split) if split_list is not None and split is not None else None
    if listed is None and list_name is not None and (folder / list_name).is_file():
        listed = read_name_list(folder / list_name)
    candidates = sorted(p for p in folder.iterdir() if p.is_dir() and is_sequence(p))
    if listed is not None:
        found = {p.name for p in candidates}
        missing = [name for name in listed if name not in found]
        if missing:
            raise BenchmarkError(f"{folder}: the split list names sequences that are not here: "
                                 f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")
        candidates = [p for p in candidates if p.name in set(listed)]
    if not candidates:
        raise BenchmarkError(f"{folder}: holds no sequence folders of this layout")
    return candidates


def first_sequence_folder(root: Path, splits: tuple[str, ...], is_sequence) -> Path | None:
    """A sequence folder of ``root`` or of one of its split folders, for telling layouts apart."""
    root = Path(root)
    for folder in [root, *(root / name for name in splits if (root / name).is_dir())]:
        try:
            children = sorted(p for p in folder.iterdir() if p.is_dir())
        except OSError:
            continue
        for child in children:
            if is_sequence(child):
                return child
    return None


# ---------------------------------------------------------------------- GT and flags
def read_boxes_as_given(path: Path) -> np.ndarray:
    """``x,y,w,h`` rows of an event benchmark's GT, taken as they are (0-based pixels, as the
    benchmarks' own Python loaders feed them to trackers); no-area rows become NaN."""
    from siamevent.data.inputs import read_gt_file

    return invalid_rows_to_nan(read_gt_file(path, allow_polygon=False, one_based=False))


def invalid_rows_to_nan(boxes: np.ndarray) -> np.ndarray:
    """Rows without a positive width and height (the benchmarks' ``0,0,0,0`` for an absent target) -> NaN."""
    boxes = np.array(boxes, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        boxes[~((boxes[:, 2] > 0) & (boxes[:, 3] > 0))] = np.nan
    return boxes


def read_flags(path: Path, num_rows: int) -> np.ndarray:
    """One integer flag a line (``0`` / ``1``), as an int array of ``num_rows``."""
    values = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        try:
            values.append(int(float(line.replace(",", " ").split()[0])))
        except ValueError as exc:
            raise BenchmarkError(f"{path}:{lineno}: expected a 0/1 flag, got {quote(line)}") from exc
    if len(values) != num_rows:
        raise BenchmarkError(f"{path}: {len(values)} flags but {num_rows} GT rows; there must be one per row")
    return np.array(values, dtype=np.int64)


def mark_absent(boxes: np.ndarray, absent: np.ndarray) -> np.ndarray:
    boxes = np.array(boxes, dtype=np.float64)
    boxes[np.asarray(absent, dtype=bool)] = np.nan
    return boxes


def images_in(folder: Path) -> list[Path]:
    from siamevent.data.inputs import list_images

    if not folder.is_dir():
        raise BenchmarkError(f"{folder}: frames folder not found")
    images = list_images(folder)
    if not images:
        raise BenchmarkError(f"{folder}: holds no images")
    return images


def single_file(folder: Path, pattern: str, preferred: str) -> Path | None:
    """``folder/preferred`` if it exists, else the one file matching ``pattern``; None if none."""
    if (folder / preferred).is_file():
        return folder / preferred
    matches = sorted(p for p in folder.glob(pattern) if p.is_file())
    if len(matches) > 1:
        raise BenchmarkError(f"{folder}: {len(matches)} files match {pattern} ({', '.join(p.name for p in matches[:3])}"
                             f"); expected one, named {preferred}")
    return matches[0] if matches else None


def uniform_times(num_rows: int, fps: float) -> np.ndarray:
    return np.round(np.arange(num_rows) * (1e6 / fps)).astype(np.int64)



class TimedSequence(BenchmarkSequence):
    """GT rows at times the layout states (or a nominal frame rate gives)."""

    def __init__(self, path: Path, groundtruth: np.ndarray, row_times_us: np.ndarray, **kw):
        super().__init__(path, groundtruth, **kw)
        self._row_times = np.asarray(row_times_us, dtype=np.int64)

    def row_times_us(self) -> np.ndarray:
        return self._row_times


class ApsFrameSequence(BenchmarkSequence):
    """A DAVIS recording: GT rows aligned with the APS frames of its AEDAT 4 file.

    Frame ``first_frame`` of the file is the first frame of the benchmark's image folder. With
    ``rows_per_frame`` m > 1 (GT faster than the frames) the m rows of a frame interval are spaced
    evenly from that frame's time to the next's, and each shows the latest frame (what a frame
    camera has at that time).
    """

    def __init__(self, path: Path, groundtruth: np.ndarray, *, images: list[Path], events_file: Path,
                 first_frame: int = 0, rows_per_frame: int = 1, **kw):
        self.first_frame, self.rows_per_frame = int(first_frame), int(rows_per_frame)
        self.num_images = len(images)
        frames = [images[row // self.rows_per_frame] for row in range(len(groundtruth))]
        super().__init__(path, groundtruth, frame_files=frames, events_file=events_file, **kw)

    def row_times_us(self) -> np.ndarray:
        from siamevent.events.formats.aedat4 import read_aedat4_frame_times

        m, count = self.rows_per_frame, self.num_images
        times = read_aedat4_frame_times(self.events_file)
        if self.first_frame < 0 or self.first_frame + count > len(times):
            raise BenchmarkError(
                f"{self.events_file}: holds {len(times)} APS frames, but the {count} images need frames "
                f"{self.first_frame} to {self.first_frame + count - 1}; check the sequence's start frame"
            )
        frames = times[self.first_frame: self.first_frame + count + 1]
        if m == 1:
            return frames[:count]
        if len(frames) == count:  # no frame after the last image: its interval repeats the one before
            if count < 2:
                raise BenchmarkError(f"{self.events_file}: one APS frame cannot space {m} GT rows in time")
            frames = np.append(frames, 2 * frames[-1] - frames[-2])
        rows = np.arange(len(self.groundtruth))
        start, step = frames[rows // m], np.diff(frames)[rows // m]
        return start + np.round((rows % m) * step / m).astype(np.int64)
