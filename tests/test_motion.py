"""Motion compensation by contrast maximisation (siamevent.motion)."""

from __future__ import annotations

import numpy as np
import pytest

from siamevent.crops import RegionEvents
from siamevent.motion import MAX_SHIFT_PX, compensate_motion, window_shift

SPAN_US = 33_000


def moving_lines(shift_x: float, shift_y: float, n: int = 4000, seed: int = 0) -> RegionEvents:
    """Events of three vertical and two horizontal lines sweeping ``(shift_x, shift_y)`` px over the window."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, SPAN_US + 1, n))
    frac = t / SPAN_US
    vertical = rng.random(n) < 0.6
    x = np.where(vertical, 20 + 15 * rng.integers(0, 3, n), rng.uniform(10, 70, n)) + shift_x * frac
    y = np.where(vertical, rng.uniform(20, 60, n), 30 + 25 * rng.integers(0, 2, n)) + shift_y * frac
    return RegionEvents(x=np.rint(x).astype(np.int64), y=np.rint(y).astype(np.int64), t=t,
                        p=rng.integers(0, 2, n).astype(np.int8), origin_x=0, origin_y=0,
                        grid_width=100, grid_height=90, region=(50.0, 45.0, 100.0, 90.0))


@pytest.mark.parametrize("shift", [(9.0, 0.0), (-6.0, 4.0), (0.0, -12.0)])
def test_the_sweep_of_a_moving_scene_is_found_and_undone(shift):
    region = moving_lines(*shift)
    dx, dy = window_shift(region, SPAN_US)
    assert dx == pytest.approx(shift[0], abs=0.75) and dy == pytest.approx(shift[1], abs=0.75)
    sharp = compensate_motion(region, SPAN_US)
    # the vertical lines end at 20, 35, 50 (+ shift): after warping, their events sit within a pixel of that
    vertical = np.isin(region.x - np.rint(shift[0] * region.t / SPAN_US).astype(np.int64), [20, 35, 50])
    assert len(sharp) == len(region)
    columns = sharp.x[vertical] - shift[0]
    assert np.mean(np.min(np.abs(columns[:, None] - np.array([20, 35, 50])[None]), axis=1) <= 1.0) > 0.95
    # sharper: fewer distinct pixels hold the events
    before = len(np.unique(region.y * 1000 + region.x))
    after = len(np.unique(sharp.y * 1000 + sharp.x))
    assert after < 0.6 * before


def test_a_still_scene_and_degenerate_regions_are_left_as_they_are():
    still = moving_lines(0.0, 0.0)
    assert window_shift(still, SPAN_US) == (0.0, 0.0)
    assert compensate_motion(still, SPAN_US) is still
    empty = RegionEvents(x=np.zeros(0, np.int64), y=np.zeros(0, np.int64), t=np.zeros(0, np.int64),
                         p=np.zeros(0, np.int8), origin_x=0, origin_y=0, grid_width=10, grid_height=10,
                         region=(5.0, 5.0, 10.0, 10.0))
    assert window_shift(empty, SPAN_US) == (0.0, 0.0)
    same_time = moving_lines(5.0, 0.0)
    same_time = RegionEvents(**{**same_time.__dict__, "t": np.full(len(same_time), SPAN_US)})
    assert window_shift(same_time, SPAN_US) == (0.0, 0.0)


def test_the_search_never_goes_beyond_its_range():
    dx, dy = window_shift(moving_lines(30.0, 0.0), SPAN_US)
    assert abs(dx) <= MAX_SHIFT_PX and abs(dy) <= MAX_SHIFT_PX


def test_tracker_and_pairs_warp_only_when_asked(tmp_path):
    from siamevent.tracking.config import tracker_preset
    from siamevent.training.config import PairConfig

    assert tracker_preset("fast").motion_compensation is False and PairConfig().motion_compensation is False
    assert tracker_preset("fast", motion_compensation=True).motion_compensation is True
