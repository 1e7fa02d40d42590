"""The tracker's confidence and state: measures, thresholds, decay, and boxes off the sensor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_tracker import HEIGHT, WIDTH, make_tracker, moving_square

from siamevent.errors import ConfigError
from siamevent.events import EventStream
from siamevent.geometry import clamp_box
from siamevent.tracking.base import STATES, TrackedBox
from siamevent.tracking.confidence import (SIDELOBE_AT_HALF, decayed, located_confidence, reported_box,
                                           state_of, visible_fraction)
from siamevent.tracking.config import TrackerConfig
from siamevent.tracking.siamese_core import peak_to_sidelobe


def test_a_lone_peak_stands_out_of_its_map_more_than_noise():
    rng = np.random.default_rng(0)
    noise = rng.normal(size=(17, 17)).astype(np.float32)
    spike = noise.copy()
    spike[8, 8] = 20.0
    assert peak_to_sidelobe(spike) > 10 > peak_to_sidelobe(noise) > 0


def test_the_two_measures_squash_into_the_unit_interval():
    assert located_confidence(0.0, 1.0, "peak") == pytest.approx(0.5)
    assert located_confidence(-3.0, 1.0, "peak") < located_confidence(3.0, 1.0, "peak") < 1.0
    assert located_confidence(1e6, 1.0, "peak") == pytest.approx(1.0)
    assert located_confidence(5.0, SIDELOBE_AT_HALF, "sidelobe") == pytest.approx(0.5)
    assert located_confidence(0.0, float("nan"), "sidelobe") == 0.0
    assert located_confidence(0.0, -2.0, "sidelobe") == 0.0


def test_states_follow_the_two_thresholds():
    config = TrackerConfig(uncertain_below=0.6, lost_below=0.3)
    assert [state_of(c, config) for c in (0.9, 0.6, 0.59, 0.3, 0.29, float("nan"))] == [
        "tracked", "tracked", "uncertain", "uncertain", "lost", "lost"]
    with pytest.raises(ConfigError, match="lost_below"):
        TrackerConfig(uncertain_below=0.2, lost_below=0.3)
    with pytest.raises(ConfigError, match="confidence_half_life_us"):
        TrackerConfig(confidence_half_life_us=0)


def test_confidence_halves_per_half_life_without_a_located_update():
    assert decayed(0.8, 0, 100) == pytest.approx(0.8)
    assert decayed(0.8, 100, 100) == pytest.approx(0.4)
    assert decayed(0.8, 300, 100) == pytest.approx(0.1)


@pytest.mark.parametrize("box, visible", [((10, 10, 20, 20), 1.0), ((-10, 10, 20, 20), 0.5),
                                          ((-15, -15, 20, 20), 0.0625), ((200, 10, 20, 20), 0.0)])
def test_visible_fraction(box, visible):
    assert visible_fraction(box, (100, 80)) == pytest.approx(visible)


def test_a_box_mostly_off_the_sensor_is_lost_and_reported_on_it():
    config = TrackerConfig()
    kept = reported_box((-8.0, 10.0, 20.0, 20.0), 0.9, (100, 80), config)
    assert kept.state == "tracked" and tuple(kept) == (-8.0, 10.0, 20.0, 20.0)
    off = reported_box((-15.0, 70.0, 20.0, 20.0), 0.9, (100, 80), config)
    assert off.state == "lost" and off.confidence == pytest.approx(0.9)
    assert tuple(off) == (0.0, 60.0, 20.0, 20.0) == clamp_box((-15.0, 70.0, 20.0, 20.0), 100, 80, min_size=0.0)
    assert visible_fraction(off, (100, 80)) == 1.0
    assert clamp_box((-5.0, -5.0, 300.0, 20.0), 100, 80, min_size=0.0) == (0.0, 0.0, 100.0, 20.0)
    doubted = reported_box((-8.0, 10.0, 20.0, 20.0), 0.0, (100, 80), config)  # lost by its confidence
    assert doubted.state == "lost" and tuple(doubted) == (0.0, 10.0, 20.0, 20.0)


def test_every_update_reports_a_confidence_and_a_state():
    stream, boxes, ts = moving_square()
    rows = list(make_tracker(edge_detector=False).track(stream, boxes[0], ts))
    assert rows[0][1].confidence == 1.0 and rows[0][1].state == "tracked"
    for _, box, _ in rows:
        assert isinstance(box, TrackedBox) and 0.0 <= box.confidence <= 1.0 and box.state in STATES
    tracker = make_tracker(edge_detector=False)
    result = tracker.collect(tracker.track(stream, boxes[0], ts))
    np.testing.assert_allclose(result.confidence, [b.confidence for _, b, _ in rows])


def test_the_located_confidence_is_the_squashed_peak_logit():
    stream, boxes, ts = moving_square()
    tracker = make_tracker(edge_detector=False)
    tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    peaks = []
    locate = tracker.locator.locate
    tracker.locator.locate = lambda *a, **k: peaks.append(locate(*a, **k)) or peaks[-1]
    box = tracker.update(tracker.window(stream, int(ts[0]), int(ts[1])), int(ts[1]))
    assert box.confidence == pytest.approx(1.0 / (1.0 + math.exp(-peaks[0].peak_score)))


def test_an_update_without_events_lowers_the_confidence_instead_of_keeping_it():
    stream, boxes, ts = moving_square()
    tracker = make_tracker(confidence_half_life_us=10_000, uncertain_below=0.5, lost_below=0.25)
    tracker.init(tracker.init_events(stream, 0), boxes[0], 0)
    first = tracker.update(EventStream.empty(WIDTH, HEIGHT), 10_000)
    later = tracker.update(EventStream.empty(WIDTH, HEIGHT), 40_000)
    assert tuple(first) == tuple(later) == tuple(boxes[0])
    assert first.confidence == pytest.approx(0.5) and later.confidence == pytest.approx(1 / 16)
    assert (first.state, later.state) == ("tracked", "lost")
    assert tracker.num_skipped == 2


def test_a_box_pushed_mostly_off_the_sensor_is_lost_and_stays_on_it():
    stream, _, ts = moving_square()
    corner = (WIDTH - 6.0, HEIGHT - 6.0, 20.0, 20.0)  # its centre is clamped onto the corner: 1/4 visible
    for _, box, _ in make_tracker(edge_detector=False).track(stream, corner, ts[:3]):
        x, y, w, h = box
        assert box.state == "lost" and 0 <= x and x + w <= WIDTH and 0 <= y and y + h <= HEIGHT


def test_an_opencv_tracker_that_reports_a_loss_gives_the_last_box_as_lost(monkeypatch):
    from siamevent.baselines import opencv_trackers

    class Flaky:
        def __init__(self):
            self.answers = [(True, (5, 6, 10, 12)), (False, (0, 0, 0, 0))]

        def init(self, image, rect):
            pass

        def update(self, image):
            return self.answers.pop(0)

    monkeypatch.setattr(opencv_trackers, "create_opencv_tracker", lambda algorithm: Flaky())
    core = opencv_trackers.OpenCVImageTracker("csrt")
    core.init(np.zeros((40, 40, 3), np.uint8), (1, 2, 10, 12))
    found, missed = (core.update(np.zeros((40, 40, 3), np.uint8)) for _ in range(2))
    assert (found.state, missed.state) == ("tracked", "lost")
    assert tuple(missed) == tuple(found) == (5.0, 6.0, 10.0, 12.0) and math.isnan(missed.confidence)
