"""Turn a video (see :mod:`siamevent.data.inputs`) into a sequence directory of simulated events.

The frames stream through once: original frames -> optional flow upsampling ->
grayscale -> :class:`~siamevent.simulator.EventSimulator`. Only the events and
the last 16 (upsampled) frames, for the blur, are held in memory.

What lands in the sequence directory beside the events, GT and ``meta.json``:

* ``frames/``: the original frames, one per GT row. Image inputs in JPEG or PNG
  are copied byte for byte (never re-encoded); other inputs are written as PNG.
* ``frame_timestamps.txt``: µs per original frame (equal to ``timestamps.txt``).
* ``blur_N/``: one JPEG (quality 95) per GT row, the mean of the last N
  (upsampled) frames ending at that original frame. The first frames have fewer
  than N frames behind them, so they are the mean of all frames so far (frame 0 is
  the sharp frame itself). Without upsampling the N frames are original frames.

Inputs without GT get NaN rows, one per frame, so that the directory is still a
valid sequence (``siamevent info`` works); a tracker then needs an explicit init box.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections import deque
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from tqdm import tqdm

from siamevent.data.inputs import VideoInput
from siamevent.data.sequence import (
    FRAME_TIMESTAMPS_FILE,
    FRAMES_DIR,
    Sequence,
    blur_dir_name,
    check_replaceable,
    recover_replaced,
    remove_stale_staging,
    write_timestamps_us,
)
from siamevent.errors import ConfigError, SequenceError
from siamevent.events.container import EVENT_DTYPE, EventStream
from siamevent.io_utils import check_output_folder, exclusive_lock
from siamevent.simulator import (
    DEFAULT_UPSAMPLE_FPS,
    EventSimulator,
    SimulatorConfig,
    should_upsample,
    to_grayscale,
    upsample_frames,
)

BLUR_JPEG_QUALITY = 95
# Original frames from a video file are written losslessly; level 1 keeps encoding cheap.
FRAME_PNG_COMPRESSION = 1
COPYABLE_FRAME_SUFFIXES = (".jpg", ".jpeg", ".png")
UPSAMPLE_METHOD = "dis"


def resolve_upsample_fps(input_fps: float, upsample_fps: float | None) -> float | None:
    """The frame rate to interpolate to, or None for no upsampling.

    ``None`` is automatic (:data:`DEFAULT_UPSAMPLE_FPS` when the input is slower than
    100 fps); ``0`` turns upsampling off; any other value must exceed the input rate.
    """
    if upsample_fps is None:
        return DEFAULT_UPSAMPLE_FPS if should_upsample(input_fps) else None
    if upsample_fps == 0:
        return None
    if not (np.isfinite(upsample_fps) and upsample_fps > input_fps):
        raise ConfigError(
            f"upsample_fps {upsample_fps!r} must be above the input's {input_fps:g} fps "
            "(CLI: --upsample-fps F with F > fps, or --no-upsample)"
        )
    return float(upsample_fps)


def _frame_stream(video_input: VideoInput, target_fps: float | None) -> Iterator[tuple[np.ndarray, int, bool]]:
    if target_fps is None:
        for frame, t_us in zip(video_input.iter_frames(), video_input.timestamps_us):
            yield frame, int(t_us), True
        return
    yield from upsample_frames(
        video_input.iter_frames(), video_input.timestamps_us, target_fps=target_fps, method=UPSAMPLE_METHOD
    )


def _encode(image: np.ndarray, suffix: str) -> bytes:
    import cv2

    if suffix == ".jpg":
        params = [cv2.IMWRITE_JPEG_QUALITY, BLUR_JPEG_QUALITY]
    else:
        params = [cv2.IMWRITE_PNG_COMPRESSION, FRAME_PNG_COMPRESSION]
    ok, buffer = cv2.imencode(suffix, image, params)
    if not ok:
        raise SequenceError(f"OpenCV could not encode a {image.shape} frame as {suffix}")
    return buffer.tobytes()


def _blur_images(recent_frames: deque, blur_ns) -> dict[int, np.ndarray]:
    """The mean of the last N frames (all there are, if fewer) for every N, in one pass.

    Walking from the newest frame back shares the sum of the last 8 with the 16-merge,
    and float32 holds sums of up to 65,793 uint8 frames exactly: 3.8 ms for N = 8 and 16
    on 480x270 colour frames, against 13.5 ms for a float64 ``merge_frames`` call per N.
    """
    total = None
    means = {}
    for count, frame in enumerate(reversed(recent_frames), 1):
        if total is None:
            total = frame.astype(np.float32)
        else:
            np.add(total, frame, out=total)
        if count in blur_ns:
            means[count] = _as_uint8(total / count)
    for n in blur_ns:
        if n not in means:
            means[n] = _as_uint8(total / len(recent_frames))
    return means


def _as_uint8(image: np.ndarray) -> np.ndarray:
    if image.dtype == np.uint8:
        return image
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


class _FrameWriter:
    """Writes ``frames/`` and ``blur_N/`` into a staging folder as the stream goes by."""

    def __init__(self, staging: Path, video_input: VideoInput, blur_ns: tuple[int, ...]):
        self.video_input = video_input
        self.frames_dir = staging / FRAMES_DIR
        self.frames_dir.mkdir()
        self.blur_dirs = {n: staging / blur_dir_name(n) for n in blur_ns}
        for folder in self.blur_dirs.values():
            folder.mkdir()
        self.copies_originals = video_input.frame_paths is not None and all(
            p.suffix.lower() in COPYABLE_FRAME_SUFFIXES for p in video_input.frame_paths
        )

    def write_original(self, index: int, frame: np.ndarray) -> None:
        if self.copies_originals:
            source = self.video_input.frame_paths[index]
            shutil.copyfile(source, self.frames_dir / f"{index:06d}{source.suffix.lower()}")
        else:
            (self.frames_dir / f"{index:06d}.png").write_bytes(_encode(_as_uint8(frame), ".png"))

    def write_blur(self, n: int, index: int, image: np.ndarray) -> None:
        (self.blur_dirs[n] / f"{index:06d}.jpg").write_bytes(_encode(_as_uint8(image), ".jpg"))


def simulate_to_sequence(
    video_input: VideoInput,
    out_dir: str | os.PathLike,
    config: SimulatorConfig = SimulatorConfig(),
    upsample_fps: float | None = None,
    blur_ns: tuple[int, ...] = (8, 16),
    overwrite: bool = False,
    progress: bool = True,
) -> Sequence:
    """Simulate events for ``video_input`` and write the sequence directory ``out_dir``.

    ``upsample_fps``: None = automatic (240 fps below 100 fps input), 0 = off, F = to F fps.
    ``blur_ns``: the N of each ``blur_N/`` folder; ``()`` writes none.
    """
    out_dir = Path(out_dir)
    check_output_folder(out_dir.parent, "--out", out_dir)
    _refuse_input_inside(video_input.path, out_dir)
    with exclusive_lock(out_dir.parent / f".{out_dir.name}.lock", f"--out {out_dir}"):
        # A run killed mid-replacement left the old sequence aside; one killed while
        # simulating left staging folders. Both are ours (our prefixes) and only this
        # process may write this output now, so settle them before anything else.
        recover_replaced(out_dir)
        remove_stale_staging(out_dir.parent, {out_dir.name})
        check_replaceable(out_dir, overwrite)
        return _simulate_locked(video_input, out_dir, config, upsample_fps, blur_ns, overwrite, progress)


def _refuse_input_inside(input_path: Path, out_dir: Path) -> None:
    """--out must not be the input, nor hold it: replacing it would delete the video."""
    source, target = Path(input_path).resolve(), out_dir.resolve()
    if source == target or target in source.parents:
        raise SequenceError(
            f"--out {out_dir}: is the input {input_path} or holds it; writing there would replace the input. "
            "Choose another --out"
        )


def _simulate_locked(video_input, out_dir: Path, config, upsample_fps, blur_ns, overwrite, progress) -> Sequence:
    if video_input.num_frames < 2:
        raise SequenceError(
            f"{video_input.path}: {video_input.num_frames} frame(s); events need at least two frames"
        )
    blur_ns = tuple(int(n) for n in blur_ns)
    if any(n < 1 for n in blur_ns) or len(set(blur_ns)) != len(blur_ns):
        raise ConfigError(f"blur_ns {list(blur_ns)}: each N must be a distinct integer >= 1")
    target_fps = resolve_upsample_fps(video_input.fps, upsample_fps)

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.staging.", dir=out_dir.parent))
    try:
        writer = _FrameWriter(staging, video_input, blur_ns)
        events, frames_simulated = _simulate(video_input, target_fps, config, writer, progress)

        def move_frames(sequence_tmp: Path) -> None:
            for folder in [writer.frames_dir, *writer.blur_dirs.values()]:
                os.replace(folder, sequence_tmp / folder.name)
            write_timestamps_us(sequence_tmp / FRAME_TIMESTAMPS_FILE, video_input.timestamps_us)

        has_gt = video_input.boxes is not None
        boxes = video_input.boxes if has_gt else np.full((video_input.num_frames, 4), np.nan)
        meta = {
            "name": out_dir.name,
            "source": video_input.source,
            "fps": video_input.fps,
            "num_frames": video_input.num_frames,
            "num_events": len(events.events),
            "duration_us": int(video_input.timestamps_us[-1]),
            "has_groundtruth": has_gt,
            "box_format": "x,y,w,h, 0-based pixels, top-left corner; NaN = out of view"
            + ("" if has_gt else " (no GT in the input: every row is NaN)"),
            "simulator": config.to_dict(),
            "upsample_fps": target_fps,
            "upsample_method": UPSAMPLE_METHOD if target_fps else None,
            "frames_simulated": frames_simulated,
            "frames": "copied from the input" if writer.copies_originals else "PNG",
            "blur_ns": list(blur_ns),
            "blur_frames": "mean of the last N simulated frames ending at each original frame "
            "(fewer at the start); JPEG quality 95",
        }
        return Sequence.create(
            out_dir,
            events,
            boxes,
            video_input.timestamps_us,
            meta,
            overwrite=overwrite,
            extra_writer=move_frames,
        )
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _simulate(
    video_input: VideoInput,
    target_fps: float | None,
    config: SimulatorConfig,
    writer: _FrameWriter,
    progress: bool,
) -> tuple[EventStream, int]:
    simulator = EventSimulator(video_input.width, video_input.height, config)
    # Blur frames are only needed at original frames, so keep the last max(N) frames and
    # average on demand. A RollingMerger per N works on every upsampled frame: 4.9 ms
    # each for N = 8 and 16 on 480x270 colour, ~118 ms per original at 24x upsampling.
    recent_frames: deque[np.ndarray] = deque(maxlen=max(writer.blur_dirs, default=1))
    chunks: deque[np.ndarray] = deque()
    num_events = 0
    original_index = 0
    frames_simulated = 0
    bar = tqdm(
        total=video_input.num_frames,
        desc=f"simulate {video_input.path.name}",
        unit="frame",
        disable=None if progress else True,
    )
    try:
        for frame, t_us, is_original in _frame_stream(video_input, target_fps):
            chunk = simulator.feed(to_grayscale(frame), t_us).events
            frames_simulated += 1
            if len(chunk):
                chunks.append(chunk)
                num_events += len(chunk)
            recent_frames.append(frame)
            if not is_original:
                continue
            if original_index >= video_input.num_frames:
                raise SequenceError(
                    f"{video_input.path}: the frame stream yielded more original frames than "
                    f"the {video_input.num_frames} expected"
                )
            writer.write_original(original_index, frame)
            if writer.blur_dirs:
                for n, image in _blur_images(recent_frames, writer.blur_dirs).items():
                    writer.write_blur(n, original_index, image)
            original_index += 1
            bar.update(1)
            bar.set_postfix(events=num_events, refresh=False)
    finally:
        bar.close()
    if original_index != video_input.num_frames:
        raise SequenceError(
            f"{video_input.path}: only {original_index} of {video_input.num_frames} frames could be read"
        )
    events = EventStream(_join_releasing(chunks, num_events), video_input.width, video_input.height)
    return events, frames_simulated


def _join_releasing(chunks: deque, num_events: int) -> np.ndarray:
    """Concatenate while dropping each chunk once copied: peak memory one copy, not two."""
    events = np.empty(num_events, EVENT_DTYPE)
    position = 0
    while chunks:
        chunk = chunks.popleft()
        events[position : position + len(chunk)] = chunk
        position += len(chunk)
    return events
