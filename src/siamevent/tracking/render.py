"""Videos of event streams with tracked boxes drawn on top.

Each video frame accumulates the events of ``(t_{k-1}, t_k]`` on a dark
background: ON events blue, OFF events red (the colours of most event-camera
viewers), the last polarity at a pixel winning. Predicted boxes are drawn in
green, ground truth in yellow. MP4 (``mp4v``) through OpenCV; where OpenCV
cannot write MP4, or the path ends in ``.gif``, a GIF through imageio.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import numpy as np

from siamevent.errors import SiamEventError
from siamevent.events import EventStream
from siamevent.io_utils import atomic_path

BACKGROUND_BGR = (30, 30, 30)
ON_BGR = (255, 140, 0)
OFF_BGR = (40, 40, 255)
PREDICTION_BGR = (80, 220, 80)
GROUND_TRUTH_BGR = (0, 220, 255)
#: videos of small sensors (DVS128, DAVIS240) are upscaled to at least this many pixels on the long side
MIN_LONG_SIDE = 480


def event_image(events: EventStream, scale: int = 1) -> np.ndarray:
    """``(H * scale, W * scale, 3)`` uint8 BGR image of ``events`` in polarity colours."""
    image = np.empty((events.height, events.width, 3), dtype=np.uint8)
    image[:] = BACKGROUND_BGR
    if len(events):
        colours = np.where(events.p[:, None] == 1, np.uint8(ON_BGR), np.uint8(OFF_BGR)).astype(np.uint8)
        # Fancy assignment writes in order, so the latest event at a pixel wins.
        image[events.y, events.x] = colours
    if scale > 1:
        image = np.repeat(np.repeat(image, scale, axis=0), scale, axis=1)
    return image


def draw_box(image: np.ndarray, box, colour, scale: int = 1, thickness: int = 2) -> None:
    """Draw ``box`` (sensor pixels) on ``image`` in place; NaN boxes (target out of view) are skipped."""
    import cv2

    box = np.asarray(box, dtype=np.float64)
    if not np.all(np.isfinite(box)):
        return
    x, y, w, h = box * scale
    cv2.rectangle(image, (int(round(x)), int(round(y))), (int(round(x + w)), int(round(y + h))),
                  colour, thickness)


#: most timestamps --every-ms may ask for (80 MB of int64): more is a mistyped interval, not a plan
MAX_EVERY_MS_TIMESTAMPS = 10_000_000


def timestamps_every(start_us: int, end_us: int, every_ms: float) -> np.ndarray:
    """``start, start + N ms, ...`` up to ``end_us`` (inclusive), as int64 us."""
    try:
        every_ms = float(every_ms)
    except (TypeError, ValueError):
        raise SiamEventError(f"--every-ms must be a number of milliseconds, got {every_ms!r}") from None
    if not np.isfinite(every_ms) or every_ms <= 0:
        raise SiamEventError(f"--every-ms must be a positive, finite number of milliseconds, got {every_ms}")
    span_us = int(end_us) - int(start_us)
    if every_ms * 1000 > max(span_us, 0) + 1:
        # one box at the start: an interval longer than the whole recording
        return np.array([int(start_us)], dtype=np.int64)
    step = int(round(every_ms * 1000))
    if step <= 0:
        raise SiamEventError(f"--every-ms {every_ms} rounds to 0 us; the finest interval is 0.001 ms (1 us)")
    count = span_us // step + 1
    if count > MAX_EVERY_MS_TIMESTAMPS:
        raise SiamEventError(
            f"--every-ms {every_ms} asks for {count:,} timestamps over {span_us / 1e6:.3f} s; "
            f"the limit is {MAX_EVERY_MS_TIMESTAMPS:,}: give a larger --every-ms"
        )
    return np.arange(int(start_us), int(end_us) + 1, step, dtype=np.int64)


def _check_rows(boxes, count: int, name: str):
    if boxes is None:
        return None
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if len(boxes) != count:
        raise SiamEventError(
            f"render: {name} has {len(boxes)} rows but there are {count} timestamps; "
            "give one box per timestamp"
        )
    return boxes


def render_frames(stream: EventStream, timestamps_us, boxes=None, gt=None, scale: int | None = None):
    """Yield one BGR frame per timestamp (the first shows the events up to one interval before it)."""
    from tqdm import tqdm

    ts = np.asarray(timestamps_us, dtype=np.int64)
    boxes = _check_rows(boxes, len(ts), "boxes")
    gt = _check_rows(gt, len(ts), "ground truth")
    if scale is None:
        scale = max(1, int(np.ceil(MIN_LONG_SIDE / max(stream.width, stream.height, 1))))
    first_interval = int(ts[1] - ts[0]) if len(ts) > 1 else 33_333
    starts = np.concatenate([[ts[0] - first_interval], ts[:-1]])
    for k in tqdm(range(len(ts)), desc="render", unit="frame", disable=None):
        image = event_image(stream.slice_time_right_closed(int(starts[k]), int(ts[k])), scale)
        if gt is not None:
            draw_box(image, gt[k], GROUND_TRUTH_BGR, scale)
        if boxes is not None:
            draw_box(image, boxes[k], PREDICTION_BGR, scale)
        yield image


def _write_gif(frames, path: Path, fps: float) -> None:
    import imageio.v2 as imageio

    with imageio.get_writer(path, mode="I", duration=1.0 / fps, loop=0) as writer:
        for frame in frames:
            writer.append_data(frame[:, :, ::-1])


def render_video(stream: EventStream, timestamps_us, out_path: str | os.PathLike, *, boxes=None,
                 gt=None, fps: float = 30.0, scale: int | None = None) -> Path:
    """Write the event video of ``stream`` at ``timestamps_us`` with ``boxes`` / ``gt`` drawn on it.

    Returns the path written: ``out_path``, or the same name with ``.gif`` if
    OpenCV has no MP4 encoder here.
    """
    out_path = Path(out_path)
    if len(np.asarray(timestamps_us)) == 0:
        raise SiamEventError(f"{out_path}: nothing to render: no timestamps")
    frames = render_frames(stream, timestamps_us, boxes, gt, scale)
    if out_path.suffix.lower() == ".gif":
        with atomic_path(out_path) as tmp:
            _write_gif(frames, tmp, fps)
        return out_path
    first = next(frames)
    try:
        with atomic_path(out_path) as tmp:
            _write_mp4(first, frames, tmp, fps)
        return out_path
    except _NoMp4Encoder:
        gif_path = out_path.with_suffix(".gif")
        with atomic_path(gif_path) as tmp:
            _write_gif(itertools.chain([first], frames), tmp, fps)
        return gif_path


class _NoMp4Encoder(Exception):
    """This OpenCV build cannot open an mp4v writer (raised before any frame is consumed)."""


def _write_mp4(first: np.ndarray, frames, path: Path, fps: float) -> None:
    import cv2

    height, width = first.shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width, height))
    if not writer.isOpened():
        raise _NoMp4Encoder
    try:
        for frame in itertools.chain([first], frames):
            writer.write(frame)
    finally:
        writer.release()


def render_input(input_path: str | os.PathLike, out_path: str | os.PathLike, *, boxes_path=None,
                 gt_path=None, timestamps_path=None, every_ms: float | None = None,
                 fps: float = 30.0) -> Path:
    """Render an event file or a sequence directory; see :func:`render_video`.

    A sequence supplies its ``timestamps.txt`` and (when its timestamps are
    used) its ground truth; an event file gets a frame every ``every_ms``
    (default 33.333 ms) unless ``timestamps_path`` is given.
    """
    from siamevent.data.sequence import Sequence, is_sequence_dir, read_boxes, read_timestamps_us

    from siamevent.events.streamed import open_event_source
    from siamevent.io_utils import check_output_file

    check_output_file(out_path, "--out")
    input_path = Path(input_path)
    sequence = Sequence(input_path) if input_path.is_dir() and is_sequence_dir(input_path) else None
    # frames read their windows from the file (bounded memory), not the whole stream
    stream = sequence.event_source() if sequence is not None else open_event_source(input_path)
    if timestamps_path is not None:
        timestamps = read_timestamps_us(timestamps_path)
    elif sequence is not None and every_ms is None:
        timestamps = sequence.timestamps_us
    elif len(stream):
        timestamps = timestamps_every(stream.t_first, stream.t_last, every_ms or 1000.0 / 30.0)
    else:
        raise SiamEventError(f"{input_path}: holds no events and no timestamps to render")
    gt = read_boxes(gt_path) if gt_path is not None else None
    if gt is None and sequence is not None and np.array_equal(timestamps, sequence.timestamps_us):
        gt = sequence.groundtruth
    boxes = read_boxes(boxes_path) if boxes_path is not None else None
    return render_video(stream, timestamps, out_path, boxes=boxes, gt=gt, fps=fps)
