"""Trackers defined outside the siamevent package, run by name (``outside_trackers:Replay``).

``Replay`` follows the GT with a fixed sub-pixel offset and reports fixed compute times, so two
evaluations of it give byte-identical results (what the sharding and resume tests compare).
"""

from __future__ import annotations

import numpy as np

from siamevent.tracking.base import Tracker, TrackResult


class Replay(Tracker):
    """The GT, every other row shifted right by 20.0004 px: a centre error just over precision@20's
    threshold, and on it once the box is written with 3 decimals. NaN GT rows repeat the last box."""

    def track_sequence(self, sequence, init_box=None, timestamps_us=None) -> TrackResult:
        gt = np.asarray(sequence.groundtruth, dtype=np.float64)
        ts = sequence.timestamps_us if timestamps_us is None else np.asarray(timestamps_us)
        start = len(gt) - len(ts)
        boxes = gt[start:].copy()
        for k in range(1, len(boxes)):
            if not np.all(np.isfinite(boxes[k])):
                boxes[k] = boxes[k - 1]
        boxes[1:, 0] += 20.0004 * (np.arange(1, len(boxes)) % 2)
        boxes[0] = boxes[0] if init_box is None else init_box
        return TrackResult(boxes=boxes, timestamps_us=np.asarray(ts, np.int64),
                           compute_s=0.001 + 1e-5 * np.arange(len(boxes)))


class NotATracker:
    """Has no track_sequence: the registry must refuse it by name."""
