"""Re-detection (``TrackerConfig.redetect_below``): a widened search for the first template."""

from __future__ import annotations

import numpy as np
import pytest
from test_tracker import HEIGHT, WIDTH, PeakBranches, make_tracker, moving_square, peak_map

from siamevent.errors import ConfigError
from siamevent.events import EventStream
from siamevent.tracking.config import TrackerConfig
from siamevent.tracking.siamese_core import SiameseLocator


class WideBranches(PeakBranches):
    """A 17 x 17 map for the usual search, a 33 x 33 one with its peak elsewhere for a wide one."""

    def __init__(self, usual: np.ndarray, wide: np.ndarray):
        super().__init__(usual[None])
        self.wide = wide.astype(np.float32)[None]
        self.seen = []

    def responses(self, template_features, x):
        self.seen.append(x.shape[-1])
        return self.wide if x.shape[-1] > 255 else self.maps[: len(x)]


def test_the_wide_search_maps_its_peak_back_to_sensor_pixels():
    branches = WideBranches(peak_map(8, 8), peak_map(16 + 2, 16 + 8, size=33))
    locator = SiameseLocator(branches, TrackerConfig(num_scales=1), 127, 255)
    locator.set_template(np.zeros((1, 2, 127, 127), np.float32))
    assert locator.widened_instance_size(2.0) is None  # the stride is known after the first search
    locator.locate(np.zeros((1, 2, 255, 255), np.float32), (100.0, 100.0), (20.0, 20.0), (255.0, 255.0))
    side = locator.widened_instance_size(2.0)
    assert side == 127 + 8 * 48 == 511 and (side - 127) % 8 == 0
    # 8 cells right, 2 down at stride 8 = (64, 16) instance pixels; 511 instance pixels cover 1022 sensor ones
    center, peak = locator.redetect(np.zeros((2, side, side), np.float32), (300.0, 200.0), (1022.0, 1022.0))
    assert center == pytest.approx((300.0 + 128.0, 200.0 + 32.0), abs=1.0) and peak == pytest.approx(1.0, abs=0.01)
    assert branches.seen == [255, 511]


def test_redetection_settings_are_checked():
    with pytest.raises(ConfigError, match="redetect_below"):
        TrackerConfig(redetect_below=1.5)
    with pytest.raises(ConfigError, match="redetect_accept"):
        TrackerConfig(redetect_accept=-0.1)
    with pytest.raises(ConfigError, match="redetect_scale"):
        TrackerConfig(redetect_scale=0.5)


@pytest.mark.parametrize("peak, accept, moves", [(6.0, None, True), (-3.0, None, False), (3.0, 0.9, True),
                                                 (3.0, 0.99, False)])
def test_a_doubtful_update_moves_to_a_confident_wide_match_only(peak, accept, moves):
    stream, boxes, ts = moving_square()
    tracker = make_tracker(edge_detector=False, redetect_below=0.99, redetect_accept=accept)
    tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    calls = []

    def redetect(tensor, center, search_size):
        calls.append(tensor.shape)
        return (90.0, 60.0), peak

    tracker.locator.redetect = redetect
    box = tracker.update(tracker.window(stream, int(ts[0]), int(ts[1])), int(ts[1]))
    assert len(calls) == 1 and calls[0][-1] > tracker.instance_size
    x, y, w, h = box
    assert ((x + w / 2, y + h / 2) == pytest.approx((90.0, 60.0))) == moves
    assert tracker.num_redetections == 1 and tracker.num_redetected == int(moves)
    if moves:
        assert box.confidence == pytest.approx(1 / (1 + np.exp(-peak)))


def test_a_held_box_searches_wide_once_its_confidence_has_decayed():
    stream, boxes, ts = moving_square()
    tracker = make_tracker(redetect_below=0.3, confidence_half_life_us=10_000)
    tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    tracker.update(tracker.window(stream, int(ts[0]), int(ts[1])), int(ts[1]))  # a search: the stride is known
    found = []
    tracker.locator.redetect = lambda tensor, center, size: found.append(center) or ((100.0, 70.0), 3.0)
    far = EventStream.from_arrays(np.full(50, 120), np.full(50, 90), int(ts[1]) + np.arange(1, 51) * 1000,
                                  np.ones(50), WIDTH, HEIGHT)  # no events at the box: the update is skipped
    t = int(ts[1]) + 1500
    tracker.update(far.slice_time_right_closed(int(ts[1]), t), t)
    assert not found  # still confident enough
    t2 = t + 50_000
    box = tracker.update(far.slice_time_right_closed(t, t2), t2)
    assert len(found) == 1 and tracker.num_skipped == 2
    assert (box[0] + box[2] / 2, box[1] + box[3] / 2) == pytest.approx((100.0, 70.0))


def test_redetection_with_exported_graphs_is_refused_in_one_line():
    from siamevent.errors import TrackingError

    with pytest.raises(TrackingError, match="torch backend"):
        make_tracker(redetect_below=0.3, backend="onnx")


def test_the_edge_detector_can_judge_the_events_the_search_reaches_back_to():
    stream, boxes, ts = moving_square()
    t_now, reach = int(ts[3]), 50_000
    older = stream.slice_time_right_closed(t_now - reach, t_now)  # nothing after t_now: the own window is empty
    skipped = []
    for judge_reach in (False, True):
        tracker = make_tracker(max_search_density=2.0, search_reach_us=reach, edge_detector_reach=judge_reach)
        tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
        tracker.place(tuple(boxes[3]), t_now)
        box = tracker.update(older, t_now + 20_000)
        skipped.append((tracker.num_skipped, tracker.num_reach_only))
    assert skipped == [(1, 0), (0, 1)]
    # the own window was empty: the box follows the reach-only search, but the confidence keeps
    # decaying from the last located update (the init) as a skipped update's would
    assert tracker._t_located == int(ts[0])
    half_life = tracker.config.confidence_half_life_us
    assert box.confidence <= 0.5 ** ((t_now + 20_000 - int(ts[0])) / half_life) + 1e-9
    assert tracker.collect([]).info["reach_only"] == 1
