"""Videos of event streams with tracked boxes drawn on top.

Each video frame accumulates the events of ``(t_{k-1}, t_k]`` on a dark
background: ON events blue, OFF events red (the colours of most event-camera
viewers), the last polarity at a pixel winning. Ground truth is drawn in yellow;
a predicted box in green while tracked, dashed orange while uncertain, and grey
crossed out once lost, with its state and confidence beside it. A strip under the
events says the time and the scale (small sensors are shown enlarged).

MP4 is H.264 (``yuv420p``, ``+faststart``: what browsers and phones play) through
PyAV, which ships libx264 in its wheel; without PyAV, OpenCV's MPEG-4 Part 2
(``mp4v``) with a warning. ``.gif`` through imageio. Any other name is refused
before any work: a video is never written under a name the user did not give.
"""

from __future__ import annotations

import fractions
import itertools
import os
import warnings
from pathlib import Path

import numpy as np

from siamevent.errors import SiamEventError
from siamevent.events import EventStream
from siamevent.io_utils import OutputPathError, atomic_path, check_output_file, is_stream_target
from siamevent.times import timestamps_every

BACKGROUND_BGR = (30, 30, 30)
ON_BGR = (255, 140, 0)
OFF_BGR = (40, 40, 255)
PREDICTION_BGR = (80, 220, 80)
UNCERTAIN_BGR = (0, 140, 255)
LOST_BGR = (150, 150, 150)
GROUND_TRUTH_BGR = (0, 220, 255)
CAPTION_BGR = (220, 220, 220)
#: videos of small sensors (DVS128, DAVIS240) are upscaled to at least this many pixels on the long side
MIN_LONG_SIDE = 480
#: the video types :func:`render_video` writes
VIDEO_SUFFIXES = (".mp4", ".gif")
#: height of the caption strip under each video frame, in video pixels
CAPTION_HEIGHT = 22


def check_video_path(path: str | os.PathLike, flag: str, inputs=()) -> Path:
    """Refuse, before any work, a video name this module would not write as given.

    An unknown extension or a device (``/dev/full``: an MP4 is written by seeking back
    to its index) is an error, never redirected to another name.
    """
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise OutputPathError(
            f"{flag} {path}: unknown video type {path.suffix or '(no extension)'!r}; "
            "give a name ending in .mp4 (H.264) or .gif"
        )
    if is_stream_target(path):
        raise OutputPathError(f"{flag} {path}: is a device or pipe; a video is written to a file, give a file name")
    return check_output_file(path, flag, inputs)


def video_scale(width: int, height: int) -> int:
    """The integer enlargement that brings the long side to at least :data:`MIN_LONG_SIDE` pixels."""
    return max(1, int(np.ceil(MIN_LONG_SIDE / max(width, height, 1))))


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

    corners = _corners(box, scale)
    if corners is not None:
        cv2.rectangle(image, corners[0], corners[1], colour, thickness)


def _corners(box, scale: int):
    box = np.asarray(box, dtype=np.float64)
    if not np.all(np.isfinite(box)):
        return None
    x, y, w, h = box * scale
    return (int(round(x)), int(round(y))), (int(round(x + w)), int(round(y + h)))


def draw_tracked_box(image: np.ndarray, box, state: str = "tracked", confidence: float = float("nan"),
                     scale: int = 1) -> None:
    """Draw a predicted box as its state says: green (tracked), dashed orange (uncertain) or grey and
    crossed out (lost); an uncertain or lost box is labelled with its state and confidence."""
    import cv2

    if state == "tracked":
        draw_box(image, box, PREDICTION_BGR, scale)
        return
    corners = _corners(box, scale)
    if corners is None:
        return
    (x0, y0), (x1, y1) = corners
    if state == "uncertain":
        colour = UNCERTAIN_BGR
        _dashed_rectangle(image, x0, y0, x1, y1, colour)
    else:
        colour = LOST_BGR
        cv2.rectangle(image, (x0, y0), (x1, y1), colour, 1)
        cv2.line(image, (x0, y0), (x1, y1), colour, 1)
        cv2.line(image, (x0, y1), (x1, y0), colour, 1)
    label = state if not np.isfinite(confidence) else f"{state} {confidence:.2f}"
    cv2.putText(image, label, (max(x0, 0), max(y0 - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)


def _dashed_rectangle(image: np.ndarray, x0: int, y0: int, x1: int, y1: int, colour, dash: int = 6) -> None:
    import cv2

    for (ax, ay), (bx, by) in (((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))):
        length = max(abs(bx - ax), abs(by - ay), 1)
        for start in range(0, length, 2 * dash):
            end = min(start + dash, length)
            p = (ax + (bx - ax) * start // length, ay + (by - ay) * start // length)
            q = (ax + (bx - ax) * end // length, ay + (by - ay) * end // length)
            cv2.line(image, p, q, colour, 2)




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


def render_frames(stream: EventStream, timestamps_us, boxes=None, gt=None, scale: int | None = None, *,
                  states=None, confidence=None, caption: bool = False):
    """Yield one BGR frame per timestamp (the first shows the events up to one interval before it).

    ``states`` / ``confidence`` (one per box) choose how each predicted box is drawn
    (:func:`draw_tracked_box`); ``caption`` adds a strip under the events with the time
    since the first event and the scale.
    """
    from tqdm import tqdm

    ts = np.asarray(timestamps_us, dtype=np.int64)
    boxes = _check_rows(boxes, len(ts), "boxes")
    gt = _check_rows(gt, len(ts), "ground truth")
    if scale is None:
        scale = video_scale(stream.width, stream.height)
    first_interval = int(ts[1] - ts[0]) if len(ts) > 1 else 33_333
    starts = np.concatenate([[ts[0] - first_interval], ts[:-1]])
    origin_us = stream.t_first if len(stream) else int(ts[0])
    for k in tqdm(range(len(ts)), desc="render", unit="frame", disable=None):
        image = event_image(stream.slice_time_right_closed(int(starts[k]), int(ts[k])), scale)
        if gt is not None:
            draw_box(image, gt[k], GROUND_TRUTH_BGR, scale)
        if boxes is not None:
            draw_tracked_box(image, boxes[k], "tracked" if states is None else str(states[k]),
                             float("nan") if confidence is None else float(confidence[k]), scale)
        if caption:
            image = _with_caption(image, f"t = {(int(ts[k]) - origin_us) / 1e6:.3f} s | {scale}x: 1 sensor px = "
                                         f"{scale} video px | sensor {stream.width}x{stream.height}")
        yield image


def _with_caption(image: np.ndarray, text: str) -> np.ndarray:
    import cv2

    strip = np.empty((CAPTION_HEIGHT, image.shape[1], 3), dtype=np.uint8)
    strip[:] = (0, 0, 0)
    cv2.putText(strip, text, (4, CAPTION_HEIGHT - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.4, CAPTION_BGR, 1, cv2.LINE_AA)
    return np.concatenate([image, strip], axis=0)


def render_video(stream: EventStream, timestamps_us, out_path: str | os.PathLike, *, boxes=None,
                 gt=None, fps: float = 30.0, scale: int | None = None, states=None, confidence=None) -> Path:
    """Write the event video of ``stream`` at ``timestamps_us`` with ``boxes`` / ``gt`` drawn on it.

    ``out_path`` ends in ``.mp4`` (H.264) or ``.gif``; anything else is refused
    (:func:`check_video_path`). Returns ``out_path``.
    """
    out_path = check_video_path(out_path, "--out")
    if len(np.asarray(timestamps_us)) == 0:
        raise SiamEventError(f"{out_path}: nothing to render: no timestamps")
    frames = render_frames(stream, timestamps_us, boxes, gt, scale, states=states, confidence=confidence,
                           caption=True)
    with atomic_path(out_path) as tmp:
        if out_path.suffix.lower() == ".gif":
            _write_gif(frames, tmp, fps)
        else:
            _write_mp4(frames, tmp, fps)
    return out_path


def _write_gif(frames, path: Path, fps: float) -> None:
    import imageio.v2 as imageio

    with imageio.get_writer(path, mode="I", duration=1.0 / fps, loop=0) as writer:
        for frame in frames:
            writer.append_data(frame[:, :, ::-1])


def _write_mp4(frames, path: Path, fps: float) -> None:
    """H.264 through PyAV; OpenCV's ``mp4v`` with a warning where PyAV or its libx264 is missing."""
    try:
        import av

        av.codec.Codec("libx264", "w")
    except Exception:  # noqa: BLE001 - ImportError, or a PyAV build without libx264 (av's own error types)
        warnings.warn("PyAV with libx264 is not available (pip install av): writing MPEG-4 Part 2 (mp4v) "
                      "through OpenCV, which web browsers do not play", stacklevel=3)
        _write_mp4_opencv(frames, path, fps)
        return
    frames = iter(frames)
    first = _even_sized(next(frames))
    height, width = first.shape[:2]
    with av.open(str(path), "w", format="mp4", options={"movflags": "+faststart"}) as container:
        stream = container.add_stream("libx264", rate=fractions.Fraction(fps).limit_denominator(1001))
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        for frame in itertools.chain([first], map(_even_sized, frames)):
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="bgr24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _even_sized(frame: np.ndarray) -> np.ndarray:
    """``yuv420p`` halves the colour planes: pad an odd width or height with one black row/column."""
    height, width = frame.shape[:2]
    if height % 2 == 0 and width % 2 == 0:
        return frame
    return np.pad(frame, ((0, height % 2), (0, width % 2), (0, 0)))


def _write_mp4_opencv(frames, path: Path, fps: float) -> None:
    import cv2

    frames = iter(frames)
    first = next(frames)
    height, width = first.shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width, height))
    if not writer.isOpened():
        raise SiamEventError(f"{path}: this OpenCV build cannot write MP4; pip install av (H.264), or give a .gif")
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
    (default 33.333 ms) unless ``timestamps_path`` is given or ``boxes_path`` has a ``t_us`` column.
    """
    from siamevent.data.box_files import read_box_file
    from siamevent.data.sequence import Sequence, is_sequence_dir, read_boxes, read_timestamps_us

    from siamevent.events.streamed import open_event_source

    check_video_path(out_path, "--out", [input_path])
    input_path = Path(input_path)
    sequence = Sequence(input_path) if input_path.is_dir() and is_sequence_dir(input_path) else None
    # frames read their windows from the file (bounded memory), not the whole stream
    stream = sequence.event_source() if sequence is not None else open_event_source(input_path)
    boxes, box_times = read_box_file(boxes_path) if boxes_path is not None else (None, None)
    if timestamps_path is not None:
        timestamps = read_timestamps_us(timestamps_path)
    elif box_times is not None and every_ms is None:
        timestamps = box_times  # a box file written with --with-times says when each box is
    elif sequence is not None and every_ms is None:
        timestamps = sequence.timestamps_us
    elif len(stream):
        timestamps = timestamps_every(stream.t_first, stream.t_last, every_ms or 1000.0 / 30.0)
    else:
        raise SiamEventError(f"{input_path}: holds no events and no timestamps to render")
    gt = read_boxes(gt_path) if gt_path is not None else None
    if gt is None and sequence is not None and np.array_equal(timestamps, sequence.timestamps_us):
        gt = sequence.groundtruth
    return render_video(stream, timestamps, out_path, boxes=boxes, gt=gt, fps=fps)
