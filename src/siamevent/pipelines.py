"""What ``siamevent track`` and ``siamevent demo`` do: files in, boxes and videos out.

The tracker itself (:mod:`siamevent.tracking.siamevent_tracker`) does no I/O;
these functions read the input, pick the defaults a sequence directory supplies,
run the tracker, and write boxes, scores and the overlay video. They sit above both
``siamevent.tracking`` and ``siamevent.evaluation`` (the score), so no layer imports upward.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from siamevent.data.box_files import BoxColumns
from siamevent.errors import TrackingError
from siamevent.tracking.base import STATES, TrackedBox, box_json_fields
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
    span: TimeSpan | None = None,
    gt_name: str | None = None,
    box_columns: BoxColumns | None = None,
    select_init=None,
    json_lines: TextIO | None = None,
    device: str = "cpu",
) -> dict:
    """Track through an event file, a sequence directory or an RPG recording folder and write one
    ``x,y,w,h`` line per timestamp.

    A sequence directory supplies the defaults: its first GT row as ``init_box``
    and its ``timestamps.txt``; so does an RPG recording (``events.txt`` +
    ``groundtruth/``) for its object ``gt_name``. A plain event file needs ``init_box``
    (or ``select_init(stream, t_us)``, which returns one) and ``timestamps_path`` or
    ``every_ms``: from the first event (``span`` moves the start and the end) to the last.
    ``box_columns`` adds the time and the confidence to each row of ``out``;
    ``json_lines`` gets ``{"t_us", "box", "confidence", "state"}`` per row.
    Returns ``{"frames", "seconds", "fps", "out", "template", "states"}`` plus ``"video"`` and,
    when the timestamps are the ground truth's, ``"success"`` (got10k success score).
    """
    from siamevent.data.rpg import RPG_EVENTS_FILE, RPG_SENSOR_SIZE, is_rpg_recording, rpg_object_groundtruth
    from siamevent.data.sequence import SEQUENCE_FILES, Sequence, check_timestamps_in_recording, is_sequence_dir
    from siamevent.data.sequence import read_timestamps_us
    from siamevent.events.streamed import open_event_source
    from siamevent.geometry import check_init_box
    from siamevent.io_utils import check_output_file
    from siamevent.times import timestamps_every
    from siamevent.tracking.render import check_video_path

    input_path = Path(input_path)
    span = span or TimeSpan()
    if timestamps_path is not None and every_ms is not None:
        raise TrackingError("give either --timestamps or --every-ms, not both")
    if span.given and every_ms is None:
        raise TrackingError("--start-s/--start-us/--end-s/--end-us set the span of --every-ms N; pass --every-ms "
                            "(with --timestamps, list only the times wanted)")
    # Outputs are checked before any tracking, not after it.
    inputs = [input_path, *([timestamps_path] if timestamps_path is not None else [])]
    if input_path.is_dir():
        inputs += [input_path / name for name in (*SEQUENCE_FILES, RPG_EVENTS_FILE)]
    check_output_file(out, "--out", inputs)
    if video is not None:
        check_video_path(video, "--video", inputs)
    reach_us = (tracker.config if tracker is not None else tracker_preset(config)).reach_us
    # Events are read window by window (siamevent.events.streamed), never the whole file:
    # memory stays bounded whatever the file's size, and the boxes are the same.
    sequence = (Sequence(input_path, stream_events=True)
                if input_path.is_dir() and is_sequence_dir(input_path) else None)
    rpg = sequence is None and is_rpg_recording(input_path)
    if gt_name is not None and not rpg:
        raise TrackingError(f"{input_path}: --gt-name picks an object of an RPG recording folder "
                            "(events.txt + groundtruth/NAME.txt); this input is not one")
    gt_timestamps = gt_boxes = None
    if sequence is not None:
        stream = sequence.events()
        gt_timestamps, gt_boxes = sequence.timestamps_us, sequence.groundtruth
    elif rpg:
        width, height = RPG_SENSOR_SIZE
        stream = open_event_source(input_path / RPG_EVENTS_FILE, history_us=reach_us, width=width, height=height)
        if gt_name is not None or (init_box is None and select_init is None):
            gt_timestamps, gt_boxes = rpg_object_groundtruth(input_path, gt_name)
    elif input_path.is_dir():
        raise TrackingError(
            f"{input_path}: a directory but neither a sequence (groundtruth_rect.txt, meta.json) "
            "nor an RPG recording (events.txt + groundtruth/)"
        )
    else:
        stream = open_event_source(input_path, history_us=reach_us)
        if init_box is None and select_init is None:
            raise TrackingError(f"{input_path}: an event file has no ground truth; pass --init x,y,w,h")

    if timestamps_path is not None:
        timestamps = read_timestamps_us(timestamps_path)
        check_timestamps_in_recording(timestamps, stream.t_first if len(stream) else None,
                                      stream.t_last if len(stream) else None, timestamps_path, input_path)
    elif every_ms is not None:
        if not len(stream):
            raise TrackingError(f"{input_path}: holds no events, so --every-ms has no time span")
        default_start = int(gt_timestamps[0]) if gt_timestamps is not None else stream.t_first
        start, end = span.resolve(stream.t_first, stream.t_last, default_start)
        timestamps = timestamps_every(start, end, every_ms)
    elif gt_timestamps is not None:
        timestamps = gt_timestamps
    else:
        raise TrackingError(f"{input_path}: pass --timestamps TS.txt or --every-ms N for an event file")

    if select_init is not None:
        init_box = select_init(stream, int(timestamps[0]))
    if init_box is None:
        if span.given and int(timestamps[0]) != int(gt_timestamps[0]):
            raise TrackingError(f"{input_path}: the first time ({int(timestamps[0])} us) is not the first GT row's "
                                f"({int(gt_timestamps[0])} us); pass --init x,y,w,h, the box at that time")
        init_box = sequence.init_box if sequence is not None else gt_boxes[0]  # the sequence's checks it
    check_init_box(init_box, stream.width, stream.height)

    tracker = tracker if tracker is not None else SiamEventTracker.from_pretrained(config, weights, device)
    if sequence is not None:
        result = tracker.track_sequence(sequence, init_box, timestamps)
    else:
        result = tracker.collect(tracker.track(stream, init_box, timestamps), template="events")
    (box_columns or BoxColumns()).write(out, result.timestamps_us, result.boxes, result.confidence)
    if json_lines is not None:
        for t_us, box, confidence, state in zip(result.timestamps_us, result.boxes, result.confidence, result.states):
            json_lines.write(json.dumps({"t_us": int(t_us), **box_json_fields(TrackedBox(box, confidence, state))})
                             + "\n")
        json_lines.flush()
    seconds = float(result.compute_s.sum())
    summary = {
        "frames": int(len(result.boxes)),
        "seconds": round(seconds, 4),
        "fps": round(len(result.boxes) / seconds, 2) if seconds > 0 else None,
        "out": str(out),
        # what built the template: edge_init, events, first_window (none before the init time showed
        # the target), none (no window did), or frame
        "template": result.info.get("template"),
        "states": {state: int(np.count_nonzero(result.states == state)) for state in STATES},
    }
    gt = None
    if gt_timestamps is not None and np.array_equal(result.timestamps_us, gt_timestamps):
        from siamevent.evaluation.metrics import evaluate_boxes

        gt = gt_boxes
        summary["success"] = round(float(evaluate_boxes(result.boxes, gt).success_score), 4)
    if video is not None:
        from siamevent.tracking.render import render_video

        # a fresh reader: a forward-only one has moved past the start while tracking
        frames_source = (sequence.event_source() if sequence is not None
                         else open_event_source(stream.path, width=stream.width, height=stream.height))
        summary["video"] = str(render_video(frames_source, result.timestamps_us, video, boxes=result.boxes, gt=gt,
                                            states=result.states, confidence=result.confidence))
    return summary


@dataclass(frozen=True)
class TimeSpan:
    """Where ``--every-ms`` starts and ends: ``*_s`` in seconds after the first event,
    ``*_us`` absolute on the file's clock; unset ends are the default start and the last event."""

    start_s: float | None = None
    start_us: int | None = None
    end_s: float | None = None
    end_us: int | None = None

    @property
    def given(self) -> bool:
        return any(v is not None for v in (self.start_s, self.start_us, self.end_s, self.end_us))

    def resolve(self, t_first: int, t_last: int, default_start: int) -> tuple[int, int]:
        """``(start_us, end_us)``, checked to lie in order and to overlap the recording."""
        for name in ("start_s", "end_s"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value >= 0):
                raise TrackingError(f"--{name.replace('_', '-')} must be a finite number of seconds >= 0 "
                                    f"(counted from the first event), got {value}")
        start = (self.start_us if self.start_us is not None else
                 t_first + int(round(self.start_s * 1e6)) if self.start_s is not None else default_start)
        end = (self.end_us if self.end_us is not None else
               t_first + int(round(self.end_s * 1e6)) if self.end_s is not None else t_last)
        if start > t_last or end < t_first:
            raise TrackingError(f"the span {start}..{end} us lies outside the recording ({t_first}..{t_last} us, "
                                f"{(t_last - t_first) / 1e6:.3f} s); --start-s and --end-s count from the first event")
        if end <= start:
            raise TrackingError(f"the end ({end} us) must come after the start ({start} us)")
        return int(start), int(end)


def run_demo(out_dir: str | os.PathLike = "siamevent-demo", *, config: str = "fast",
             weights: str | os.PathLike | None = None, seed: int = DEMO_SEED) -> dict:
    """Generate one procedural scene, track it with the shipped weights, write the video and boxes.

    Writes ``<out_dir>/sequence/`` (the scene), ``boxes.txt`` and ``demo.mp4`` (H.264).
    Returns :func:`track_input`'s summary.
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
