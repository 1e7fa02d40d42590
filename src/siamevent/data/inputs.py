"""Readers for the videos that ``siamevent simulate`` turns into event sequences.

:func:`load_video_input` recognises four inputs and returns one :class:`VideoInput`:

* an **OTB** folder: ``img/*.jpg`` + ``groundtruth_rect.txt`` (``x y w h``, 1-based);
* a **VOT** folder: ``*.jpg``, ``color/*.jpg`` or ``img/*.jpg`` + ``groundtruth.txt``
  with 4 values (``x,y,w,h``) or 8 (a rotated polygon ``x1,y1,...,x4,y4``), 1-based;
* an **image folder** without GT, optionally with ``timestamps.txt`` (seconds per
  image, the ESIM / vid2e convention); images in the folder itself or in
  ``images/``, ``imgs/``, ``img/`` or ``frames/``;
* a **video file** that OpenCV can open (``.mp4``, ``.avi``, ...).

Boxes come out 0-based ``x, y, w, h`` (1 is subtracted from x and y); a polygon
becomes its axis-aligned bounding box. NaN rows (target out of view) are kept.
Times are int64 microseconds starting at 0 at the first frame.

Frame rate, in order of precedence (the order the ``simulate`` contract names):
``timestamps.txt`` (the real capture times); the folder's ``meta.json`` ``fps``;
the ``fps`` argument (the CLI's ``--fps``); the video container's frame rate;
:data:`DEFAULT_FPS`. A ``--fps`` that disagrees with a file is ignored with a warning.
"""

from __future__ import annotations

import json
import os
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from siamevent.errors import SequenceError, quote

#: Frame rate used when neither timestamps, ``--fps``, ``meta.json`` nor the container give one.
DEFAULT_FPS = 30.0
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")
OTB_GT_FILE = "groundtruth_rect.txt"
VOT_GT_FILE = "groundtruth.txt"
INPUT_TIMESTAMPS_FILE = "timestamps.txt"
INPUT_META_FILE = "meta.json"
#: Sub-folders searched for images, in order, when the folder itself holds none.
IMAGE_SUBDIRS = ("img", "color", "images", "imgs", "frames")


@dataclass(frozen=True, eq=False)
class VideoInput:
    """A video to simulate: its frames (lazily), their times, and the GT boxes if any."""

    kind: str  # "otb", "vot", "image_folder" or "video"
    path: Path
    width: int
    height: int
    fps: float
    timestamps_us: np.ndarray  # (N,) int64, starts at 0
    boxes: np.ndarray | None  # (N, 4) 0-based x, y, w, h; NaN rows kept; None without GT
    frame_paths: tuple[Path, ...] | None  # one per frame for image inputs, None for a video file
    source: dict = field(default_factory=dict)  # provenance for the sequence's meta.json

    @property
    def num_frames(self) -> int:
        return len(self.timestamps_us)

    def iter_frames(self) -> Iterator[np.ndarray]:
        """Yield each frame once, decoded on demand, as BGR uint8 ``(height, width, 3)``."""
        if self.frame_paths is not None:
            return self._iter_image_frames()
        return self._iter_video_frames()

    def _iter_image_frames(self) -> Iterator[np.ndarray]:
        import cv2

        for path in self.frame_paths:
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                raise SequenceError(f"{path}: unreadable image (OpenCV cannot decode it); replace or remove it")
            self._check_frame_size(image, path)
            yield image

    def _iter_video_frames(self) -> Iterator[np.ndarray]:
        import cv2

        capture = _open_video(self.path)
        try:
            for index in range(self.num_frames):
                ok, image = capture.read()
                if not ok:
                    raise SequenceError(
                        f"{self.path}: frame {index} could not be decoded on the second pass "
                        f"(the first pass counted {self.num_frames}); the file may be damaged"
                    )
                if image.ndim == 2:
                    image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
                self._check_frame_size(image, f"{self.path} frame {index}")
                yield image
        finally:
            capture.release()

    def _check_frame_size(self, image: np.ndarray, where) -> None:
        if image.shape[1] != self.width or image.shape[0] != self.height:
            raise SequenceError(
                f"{where}: frame is {image.shape[1]}x{image.shape[0]} but the first frame is "
                f"{self.width}x{self.height}; all frames of a video must have one size"
            )


def load_video_input(path: str | os.PathLike, fps: float | None = None, *, polygon_rule: str = "axis") -> VideoInput:
    """Recognise the layout at ``path`` and read its frame list, times and boxes.

    ``polygon_rule`` turns VOT polygons into boxes (:func:`polygons_to_boxes`)."""
    path = Path(path)
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise SequenceError(f"fps must be a positive number, got {fps!r} (CLI: --fps)")
    if not path.exists():
        raise SequenceError(f"{path}: input not found; give an OTB/VOT folder, an image folder or a video file")
    if path.is_file():
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise SequenceError(
                f"{path}: unknown input file type '{path.suffix}'; expected a video "
                f"({', '.join(VIDEO_SUFFIXES)}) or a folder"
            )
        return _load_video_file(path, fps)
    return _load_folder(path, fps, polygon_rule)


# ----------------------------------------------------------------- folders
def _load_folder(folder: Path, fps_argument: float | None, polygon_rule: str = "axis") -> VideoInput:
    if (folder / "events.h5").is_file():
        raise SequenceError(
            f"{folder}: already a simulated sequence directory (it holds events.h5); "
            "give the original video or image folder instead"
        )
    frame_paths = _find_frames(folder)
    if (folder / OTB_GT_FILE).is_file():
        kind, gt_path = "otb", folder / OTB_GT_FILE
    elif (folder / VOT_GT_FILE).is_file():
        kind, gt_path = "vot", folder / VOT_GT_FILE
    else:
        kind, gt_path = "image_folder", None
    width, height = _common_image_size(frame_paths)
    meta = _read_folder_meta(folder)

    timestamps_path = folder / INPUT_TIMESTAMPS_FILE
    if timestamps_path.is_file():
        timestamps_us = _read_seconds_timestamps(timestamps_path, len(frame_paths))
        fps = _fps_from_timestamps(timestamps_us)
        fps_source = INPUT_TIMESTAMPS_FILE
        if fps_argument is not None:
            warnings.warn(
                f"{timestamps_path}: the frame times come from this file; --fps {fps_argument} is ignored",
                stacklevel=2,
            )
    else:
        fps, fps_source = _choose_fps(fps_argument, meta.get("fps"), folder / INPUT_META_FILE)
        timestamps_us = _uniform_timestamps(len(frame_paths), fps)

    boxes = None
    if gt_path is not None:
        boxes = read_gt_file(gt_path, allow_polygon=kind == "vot", polygon_rule=polygon_rule)
        if len(boxes) != len(frame_paths):
            raise SequenceError(
                f"{gt_path}: {len(boxes)} GT rows but {len(frame_paths)} frames in "
                f"{frame_paths[0].parent}; there must be one row per frame"
            )

    source = {
        "kind": kind,
        "path": str(folder.resolve()),
        "frames_dir": str(frame_paths[0].parent.resolve()),
        "num_frames": len(frame_paths),
        "fps": fps,
        "fps_source": fps_source,
        "gt_file": gt_path.name if gt_path else None,
        "gt_conversion": _GT_CONVERSION[kind] if polygon_rule == "axis" or kind != "vot"
        else "1-based; polygon -> got10k's area-preserving box; 0-based (x-1, y-1)",
    }
    if meta:
        source["input_meta"] = meta
    return VideoInput(
        kind=kind,
        path=folder,
        width=width,
        height=height,
        fps=fps,
        timestamps_us=timestamps_us,
        boxes=boxes,
        frame_paths=tuple(frame_paths),
        source=source,
    )


_GT_CONVERSION = {
    "otb": "1-based x,y,w,h -> 0-based (x-1, y-1)",
    "vot": "1-based; polygon -> axis-aligned box; 0-based (x-1, y-1)",
    "image_folder": None,
    "video": None,
}


def _natural_key(path: Path):
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]


def list_images(folder: Path) -> list[Path]:
    """The images of ``folder``, sorted by name with numbers compared as numbers."""
    return sorted(
        (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
        key=_natural_key,
    )


def _find_frames(folder: Path) -> list[Path]:
    images = list_images(folder)
    if images:
        return images
    for name in IMAGE_SUBDIRS:
        if (folder / name).is_dir():
            images = list_images(folder / name)
            if images:
                return images
    raise SequenceError(
        f"{folder}: unknown layout: no images ({', '.join(IMAGE_SUFFIXES)}) in the folder or in "
        f"{', '.join(s + '/' for s in IMAGE_SUBDIRS)}; expected OTB (img/ + {OTB_GT_FILE}), "
        f"VOT ({VOT_GT_FILE} + images) or an image folder (optionally with {INPUT_TIMESTAMPS_FILE})"
    )


def _common_image_size(frame_paths: list[Path]) -> tuple[int, int]:
    """Read only the image headers (fast) so a size change fails before any simulation."""
    from PIL import Image, UnidentifiedImageError

    first_size = None
    for index, path in enumerate(frame_paths):
        try:
            with Image.open(path) as image:
                size = image.size
                image_format = image.format
        except (UnidentifiedImageError, OSError) as exc:
            raise SequenceError(f"{path}: unreadable image (frame {index}: {str(exc)[:80]}); replace or remove it") from exc
        if image_format == "JPEG":
            check_jpeg_complete(path, index)
        if first_size is None:
            first_size = size
        elif size != first_size:
            raise SequenceError(
                f"{path}: frame is {size[0]}x{size[1]} but {frame_paths[0].name} is "
                f"{first_size[0]}x{first_size[1]}; all frames of a video must have one size"
            )
    return int(first_size[0]), int(first_size[1])


#: bytes that may follow a JPEG's end-of-image marker in files from real cameras and tools
JPEG_TAIL_PADDING = b"\x00\r\n \t"
JPEG_END_OF_IMAGE = b"\xff\xd9"


def check_jpeg_complete(path: Path, index: int) -> None:
    """Refuse a JPEG cut short, naming the frame.

    OpenCV decodes a truncated JPEG without failing: libjpeg prints "Premature end of
    JPEG file" to stderr and the missing rows come back grey, which the simulator turns
    into a burst of events (30x the real count in one test). A complete JPEG ends with
    the end-of-image marker FFD9; a file that does not (apart from padding) is decoded
    fully by PIL, which raises on truncation, so files with data appended after the
    image still pass.
    """
    with open(path, "rb") as handle:
        handle.seek(0, os.SEEK_END)
        size = handle.tell()
        handle.seek(max(size - 64, 0))
        tail = handle.read().rstrip(JPEG_TAIL_PADDING)
    if tail.endswith(JPEG_END_OF_IMAGE):
        return
    from PIL import Image

    try:
        with Image.open(path) as image:
            image.load()
    except (OSError, SyntaxError) as exc:
        raise SequenceError(
            f"{path}: frame {index} is a truncated or corrupt JPEG (no end-of-image marker FFD9; "
            f"PIL: {str(exc)[:80]}); replace or remove the frame"
        ) from exc


def _read_folder_meta(folder: Path) -> dict:
    path = folder / INPUT_META_FILE
    if not path.is_file():
        return {}
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise SequenceError(f"{path}: invalid JSON ({exc}); fix or remove the file") from exc
    if not isinstance(meta, dict):
        raise SequenceError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    return meta


def _choose_fps(fps_argument, declared_fps, declared_where) -> tuple[float, str]:
    if declared_fps is not None:
        if isinstance(declared_fps, bool) or not isinstance(declared_fps, (int, float)) or not (
            np.isfinite(declared_fps) and declared_fps > 0
        ):
            raise SequenceError(
                f"{declared_where}: field 'fps' must be a positive number, got {declared_fps!r}; "
                "fix it or pass --fps"
            )
        if fps_argument is not None and float(fps_argument) != float(declared_fps):
            warnings.warn(
                f"{declared_where}: declares fps {declared_fps}; --fps {fps_argument} is ignored "
                "(edit meta.json to change the frame rate)",
                stacklevel=3,
            )
        return float(declared_fps), str(Path(declared_where).name)
    if fps_argument is not None:
        return float(fps_argument), "argument"
    return DEFAULT_FPS, "default"


def _uniform_timestamps(num_frames: int, fps: float) -> np.ndarray:
    return np.round(np.arange(num_frames) * (1e6 / fps)).astype(np.int64)


def _read_seconds_timestamps(path: Path, num_frames: int) -> np.ndarray:
    """Seconds per image, one a line (vid2e); returned as µs relative to the first."""
    seconds = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            value = float(line.replace(",", " ").split()[0])
        except ValueError as exc:
            raise SequenceError(f"{path}:{lineno}: non-numeric timestamp {quote(line)} (expected seconds)") from exc
        if not np.isfinite(value):
            raise SequenceError(f"{path}:{lineno}: non-finite timestamp {quote(line)} (expected seconds)")
        if abs(value) * 1e6 >= 2.0**63:
            raise SequenceError(f"{path}:{lineno}: timestamp {value:g} s is beyond the int64 microsecond range")
        seconds.append(value)
    if len(seconds) != num_frames:
        raise SequenceError(
            f"{path}: {len(seconds)} timestamps but {num_frames} images; there must be one per image"
        )
    timestamps_us = np.round(np.array(seconds, dtype=np.float64) * 1e6).astype(np.int64)
    timestamps_us -= timestamps_us[0]
    steps = np.diff(timestamps_us)
    if np.any(steps <= 0):
        bad = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise SequenceError(
            f"{path}: timestamps go backwards or repeat at image {bad} "
            f"({seconds[bad - 1]} s -> {seconds[bad]} s); times must increase strictly"
        )
    return timestamps_us


def _fps_from_timestamps(timestamps_us: np.ndarray) -> float:
    if len(timestamps_us) < 2:
        return DEFAULT_FPS
    return float(1e6 / np.median(np.diff(timestamps_us)))


#: how a VOT polygon ``x1,y1,...,x4,y4`` becomes an ``x,y,w,h`` box (:func:`polygons_to_boxes`)
POLYGON_RULES = ("axis", "area")


def check_polygon_rule(rule: str) -> None:
    if rule not in POLYGON_RULES:
        raise SequenceError(f"polygon rule {rule!r}: choose one of {', '.join(POLYGON_RULES)} (CLI: --polygon-rule)")


def polygons_to_boxes(polygons, rule: str = "axis") -> np.ndarray:
    """``(N, 8)`` polygons ``x1,y1,...,x4,y4`` -> ``(N, 4)`` boxes ``x,y,w,h`` in the same pixel frame.

    * ``"axis"``: the axis-aligned bounding box of the four corners (``min x, min y, max x - min x,
      max y - min y``); siamevent's rule, the default.
    * ``"area"``: got10k's (``got10k.datasets.VOT._corner2rect``, as pysot's VOT loader): a box
      centred on the corners' mean whose area is the polygon's (``|p1 - p2| * |p2 - p3|``), with
      the bounding box's aspect ratio, then 1 px added to w and h as got10k does.

    NaN rows (target out of view) stay NaN.
    """
    check_polygon_rule(rule)
    corners = np.asarray(polygons, dtype=np.float64).reshape(-1, 8)
    xs, ys = corners[:, 0::2], corners[:, 1::2]
    x1, x2, y1, y2 = xs.min(axis=1), xs.max(axis=1), ys.min(axis=1), ys.max(axis=1)
    if rule == "axis":
        return np.stack([x1, y1, x2 - x1, y2 - y1], axis=1)
    polygon_area = (np.linalg.norm(corners[:, 0:2] - corners[:, 2:4], axis=1)
                    * np.linalg.norm(corners[:, 2:4] - corners[:, 4:6], axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.sqrt(polygon_area / ((x2 - x1) * (y2 - y1)))
    w, h = scale * (x2 - x1) + 1.0, scale * (y2 - y1) + 1.0
    cx, cy = xs.mean(axis=1), ys.mean(axis=1)
    return np.stack([cx - w / 2.0, cy - h / 2.0, w, h], axis=1)


def read_gt_file(path: Path, *, allow_polygon: bool, polygon_rule: str = "axis", one_based: bool = True) -> np.ndarray:
    """Boxes of a GT text file (comma, tab, space or ``;`` separated; 4 values a row, or 8 for a
    polygon where ``allow_polygon``), NaN rows kept; 1 is subtracted from x and y where ``one_based``."""
    check_polygon_rule(polygon_rule)
    path = Path(path)
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        parts = line.replace(",", " ").replace("\t", " ").replace(";", " ").split()
        try:
            values = np.array([float(v) for v in parts], dtype=np.float64)
        except ValueError as exc:
            raise SequenceError(f"{path}:{lineno}: non-numeric box value in {quote(line)}") from exc
        if len(values) == 4:
            box = values
        elif len(values) == 8 and allow_polygon:
            box = polygons_to_boxes(values, polygon_rule)[0]
        else:
            expected = "4 values x,y,w,h or 8 polygon values" if allow_polygon else "4 values x,y,w,h"
            raise SequenceError(f"{path}:{lineno}: expected {expected}, got {len(values)}")
        rows.append(box)
    if not rows:
        raise SequenceError(f"{path}: no boxes in file")
    boxes = np.stack(rows)
    if one_based:
        boxes[:, :2] -= 1.0  # 1-based (MATLAB) -> 0-based; NaN rows stay NaN
    return boxes


# ----------------------------------------------------------------- video files
def _open_video(path: Path):
    import cv2

    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        capture.release()
        raise SequenceError(
            f"{path}: OpenCV cannot open this video (unsupported codec or damaged file); "
            "convert it to an image folder, e.g. ffmpeg -i VIDEO frames/%06d.png"
        )
    return capture


def _load_video_file(path: Path, fps_argument: float | None) -> VideoInput:
    import cv2

    capture = _open_video(path)
    try:
        container_fps = capture.get(cv2.CAP_PROP_FPS)
        # CAP_PROP_FRAME_COUNT is an estimate for many containers; count by grabbing.
        num_frames = 0
        while capture.grab():
            num_frames += 1
        width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        capture.release()
    if num_frames == 0 or width <= 0 or height <= 0:
        raise SequenceError(f"{path}: OpenCV opened the video but decoded no frames; the file may be damaged")
    if fps_argument is not None:
        fps, fps_source = float(fps_argument), "argument"
    elif np.isfinite(container_fps) and container_fps > 0:
        fps, fps_source = float(container_fps), "container"
    else:
        fps, fps_source = DEFAULT_FPS, "default"
    source = {
        "kind": "video",
        "path": str(path.resolve()),
        "num_frames": num_frames,
        "fps": fps,
        "fps_source": fps_source,
        "gt_file": None,
        "gt_conversion": None,
    }
    return VideoInput(
        kind="video",
        path=path,
        width=width,
        height=height,
        fps=fps,
        timestamps_us=_uniform_timestamps(num_frames, fps),
        boxes=None,
        frame_paths=None,
        source=source,
    )
