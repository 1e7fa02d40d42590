"""How sure a tracker is of its box, and the state it reports (:data:`~siamevent.tracking.base.STATES`).

A located update's confidence is read from the response map the search already computed
(``TrackerConfig.confidence_measure``); an update that does not search keeps the last located
confidence, halved per ``confidence_half_life_us`` since then. Two thresholds of the config turn it
into ``tracked`` / ``uncertain`` / ``lost``. A box mostly off the sensor is ``lost`` whatever its
confidence, and a lost box is reported moved wholly onto the sensor.
"""

from __future__ import annotations

import math

import numpy as np

from siamevent.geometry import clamp_box
from siamevent.tracking.base import TrackedBox
from siamevent.tracking.config import TrackerConfig

#: a box with less than this share of its area on the sensor is "mostly outside" it
MIN_VISIBLE_FRACTION = 0.5
#: the peak to sidelobe ratio that the "sidelobe" measure maps to a confidence of 1/2
SIDELOBE_AT_HALF = 5.0


def located_confidence(peak_score: float, sidelobe_ratio: float, measure: str) -> float:
    """The confidence in [0, 1] of one search step's winning peak."""
    if measure == "sidelobe":
        ratio = max(float(sidelobe_ratio), 0.0) if math.isfinite(sidelobe_ratio) else 0.0
        return ratio / (ratio + SIDELOBE_AT_HALF)
    return 1.0 / (1.0 + math.exp(-float(np.clip(peak_score, -50.0, 50.0))))


def decayed(confidence: float, elapsed_us: float, half_life_us: float) -> float:
    """``confidence`` after ``elapsed_us`` without a located update."""
    return float(confidence) * 0.5 ** (max(float(elapsed_us), 0.0) / float(half_life_us))


def visible_fraction(box, sensor_size) -> float:
    """The share of ``box``'s area (x, y, w, h) that lies on a ``(width, height)`` sensor."""
    x, y, w, h = (float(v) for v in box)
    width, height = sensor_size
    inside_w = max(min(x + w, width) - max(x, 0.0), 0.0)
    inside_h = max(min(y + h, height) - max(y, 0.0), 0.0)
    return inside_w * inside_h / (w * h) if w > 0 and h > 0 else 0.0


def state_of(confidence: float, config: TrackerConfig) -> str:
    if not confidence >= config.lost_below:  # NaN too
        return "lost"
    return "uncertain" if confidence < config.uncertain_below else "tracked"


def reported_box(box, confidence: float, sensor_size, config: TrackerConfig) -> TrackedBox:
    """The :class:`TrackedBox` a tracker yields for its ``box``: lost when mostly off the sensor, and a
    lost box moved wholly onto the sensor (a tracked or uncertain one may overhang the border)."""
    state = state_of(confidence, config)
    if sensor_size is not None and visible_fraction(box, sensor_size) < MIN_VISIBLE_FRACTION:
        state = "lost"
    if state == "lost" and sensor_size is not None:
        box = clamp_box(box, *sensor_size, min_size=0.0)
    return TrackedBox(box, confidence, state)
