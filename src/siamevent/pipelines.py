"""What ``siamevent track`` and ``siamevent demo`` do: files in, boxes and videos out.

The tracker itself (:mod:`siamevent.tracking.siamevent_tracker`) does no I/O;
these functions read the input, pick the defaults a sequence directory supplies,
run the tracker, and write boxes, scores and the overlay video. They sit above both
``siamevent.tracking`` and ``siamevent.evaluation`` (the score), so no layer imports upward.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from siamevent.errors import TrackingError
from siamevent.tracking.config import tracker_preset
from siamevent.tracking.siamevent_tracker import SiamEventTracker

#: length of the demo scene: 100 GT rows at the generator's 50 Hz
DEMO_DURATION_US = 2_000_000
#: a typical scene, not the best: of seeds 0-10 the shipped fast weights score 0.03-0.70
#: (mean 0.39), and seed 8's 0.486 is the closest to their held-out mean of 0.468 (docs/tracking.md)
DEMO_SEED = 8


def track_input(
    input_path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    init_box=None,
    timestamps_path: str | os.PathLike | None = None,
    every_ms: float | None = None,
    config: str = "fast",
    weights: str | os.PathLike | None = None,
    video: str | os.PathLike | None = None,
    tracker: SiamEventTracker | None = None,
) -> dict:
    """Track through an event file or a sequence directory and write one ``x,y,w,h`` line per timestamp.

    A sequence directory supplies the defaults: its first GT row as ``init_box``
    and its ``timestamps.txt``; a plain event file needs ``init_box`` and
    ``timestamps_path`` or ``every_ms`` (from its first event to its last).
    Returns ``{"frames", "seconds", "fps", "out"}`` plus ``"video"`` and, when the
    timestamps are the sequence's GT rows, ``"success"`` (got10k success score).
    """
    from siamevent.data.sequence import SEQUENCE_FILES, Sequence, is_sequence_dir, read_timestamps_us, write_boxes
    from siamevent.data.sequence import check_timestamps_in_recording
    from siamevent.tracking.render import timestamps_every

    from siamevent.events.streamed import open_event_source
    from siamevent.geometry import check_init_box
    from siamevent.io_utils import check_output_file

    input_path = Path(input_path)
    if timestamps_path is not None and every_ms is not None:
        raise TrackingError("give either --timestamps or --every-ms, not both")
    # Outputs are checked before any tracking, not after it.
    inputs = [input_path, *([timestamps_path] if timestamps_path is not None else [])]
    if input_path.is_dir():
        inputs += [input_path / name for name in SEQUENCE_FILES]
    check_output_file(out, "--out", inputs)
    if video is not None:
        check_output_file(video, "--video", inputs)
    # Events are read window by window (siamevent.events.streamed), never the whole file:
    # memory stays bounded whatever the file's size, and the boxes are the same.
    sequence = (Sequence(input_path, stream_events=True)
                if input_path.is_dir() and is_sequence_dir(input_path) else None)
    if sequence is None:
        if input_path.is_dir():
            raise TrackingError(
                f"{input_path}: a directory but not a sequence (it lacks groundtruth_rect.txt or meta.json)"
            )
        reach_us = (tracker.config if tracker is not None else tracker_preset(config)).reach_us
        stream = open_event_source(input_path, history_us=reach_us)
        if init_box is None:
            raise TrackingError(f"{input_path}: an event file has no ground truth; pass --init x,y,w,h")
    else:
        stream = sequence.events()
    if init_box is not None:
        check_init_box(init_box, stream.width, stream.height)
    if timestamps_path is not None:
        timestamps = read_timestamps_us(timestamps_path)
        check_timestamps_in_recording(timestamps, stream.t_first if len(stream) else None,
                                      stream.t_last if len(stream) else None, timestamps_path, input_path)
    elif every_ms is not None:
        if sequence is not None:
            start = int(sequence.timestamps_us[0])
        elif len(stream):
            start = stream.t_first
        else:
            raise TrackingError(f"{input_path}: holds no events, so --every-ms has no time span")
        timestamps = timestamps_every(start, stream.t_last if len(stream) else start, every_ms)
    elif sequence is not None:
        timestamps = sequence.timestamps_us
    else:
        raise TrackingError(f"{input_path}: pass --timestamps TS.txt or --every-ms N for an event file")

    tracker = tracker if tracker is not None else SiamEventTracker.from_pretrained(config, weights)
    if sequence is not None:
        result = tracker.track_sequence(sequence, init_box, timestamps)
    else:
        result = tracker.collect(tracker.track(stream, init_box, timestamps), template="events")
    write_boxes(out, result.boxes)
    seconds = float(result.compute_s.sum())
    summary = {
        "frames": int(len(result.boxes)),
        "seconds": round(seconds, 4),
        "fps": round(len(result.boxes) / seconds, 2) if seconds > 0 else None,
        "out": str(out),
        # what built the template: edge_init, events, first_window (none before the init time showed
        # the target), none (no window did), or frame
        "template": result.info.get("template"),
    }
    gt = None
    if sequence is not None and np.array_equal(result.timestamps_us, sequence.timestamps_us):
        from siamevent.evaluation.metrics import evaluate_boxes

        gt = sequence.groundtruth
        summary["success"] = round(float(evaluate_boxes(result.boxes, gt).success_score), 4)
    if video is not None:
        from siamevent.tracking.render import render_video

        # a fresh reader: a forward-only one has moved past the start while tracking
        frames_source = sequence.event_source() if sequence is not None else open_event_source(input_path)
        summary["video"] = str(render_video(frames_source, result.timestamps_us, video, boxes=result.boxes, gt=gt))
    return summary


def run_demo(out_dir: str | os.PathLike = "siamevent-demo", *, config: str = "fast",
             weights: str | os.PathLike | None = None, seed: int = DEMO_SEED) -> dict:
    """Generate one procedural scene, track it with the shipped weights, write the video and boxes.

    Writes ``<out_dir>/sequence/`` (the scene), ``boxes.txt`` and ``demo.mp4``
    (``demo.gif`` where OpenCV has no MP4 encoder). Returns :func:`track_input`'s summary.
    """
    from siamevent.io_utils import check_output_folder
    from siamevent.scenes.generator import SceneConfig, generate_scene

    out_dir = check_output_folder(out_dir, "--out")
    tracker = SiamEventTracker.from_pretrained(config, weights)
    # No blurred frames: the demo tracks events only, and blur rendering costs time.
    scene = generate_scene(SceneConfig(duration_us=DEMO_DURATION_US, blur_ns=()), seed)
    sequence_dir = out_dir / "sequence"
    scene.to_sequence(sequence_dir, overwrite=True)
    return track_input(sequence_dir, out_dir / "boxes.txt", video=out_dir / "demo.mp4", tracker=tracker)
