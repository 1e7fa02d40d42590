"""The speed-analysis helpers time what they say: one lap per update, warm-up laps dropped."""

from __future__ import annotations

import numpy as np
import torch

from siamevent.evaluation.speed import (
    WARMUP_UPDATES,
    record_search_tensors,
    simulate_and_track,
    timed_calls,
    timed_updates,
)
from siamevent.models import SiamEventNet
from siamevent.simulator.esim import simulate_frames
from siamevent.tracking.config import tracker_preset
from siamevent.tracking.siamevent_tracker import SiamEventTracker
from siamevent.training.config import ModelConfig

MODEL = ModelConfig(representation="count2", exemplar_size=87, instance_size=127, width_mult=0.25)


def tracker(**overrides) -> SiamEventTracker:
    torch.manual_seed(0)
    return SiamEventTracker(SiamEventNet(MODEL), MODEL, tracker_preset("fast", edge_detector=False, **overrides))


def moving_square_frames(count: int, size=(96, 72)):
    frames, boxes = [], []
    for k in range(count):
        image = np.full((size[1], size[0]), 40, np.uint8)
        x = 20 + 3 * k
        image[25:45, x:x + 20] = 220
        frames.append(image)
        boxes.append((x, 25, 20, 20))
    return frames, np.array(boxes, float), np.arange(count, dtype=np.int64) * 10_000


def test_simulate_and_track_times_one_lap_per_frame_after_the_template():
    frames, boxes, ts = moving_square_frames(10)
    timing = simulate_and_track(tracker(), frames, ts, boxes[1], upsample_fps=400.0)
    # frame 0 sets the simulator's reference, frame 1 builds the template, 8 updates follow
    assert len(timing.wall_s) == 8 - WARMUP_UPDATES == len(timing.cpu_s)
    assert np.all(timing.wall_s > 0) and np.isfinite(timing.fps) and timing.fps > 0


def test_replayed_updates_match_the_pipeline_updates():
    frames, boxes, ts = moving_square_frames(9)
    stream = simulate_frames(frames, ts)
    live = tracker()
    calls = record_search_tensors(live)
    # init at frame 1: frame 0's events lie before it, so the template is built at init
    pipeline = timed_updates(live, stream, boxes[1], ts[1:])
    assert len(calls) == len(ts) - 2 and len(pipeline.wall_s) == len(ts) - 2 - WARMUP_UPDATES
    replay = timed_calls(live.locator.locate, calls)
    assert len(replay.wall_s) == len(pipeline.wall_s)
    assert "fps" in replay.row("replay")
