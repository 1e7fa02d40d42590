"""The event simulator, flow upsampling, target edge initialisation and N-merged blur."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from siamevent.errors import ConfigError, SimulationError
from siamevent.simulator import (
    DEFAULT_UPSAMPLE_FPS,
    EventSimulator,
    RollingMerger,
    SimulatorConfig,
    merge_frames,
    should_upsample,
    simulate_frames,
    target_edge_events,
    to_grayscale,
    interpolate_between,
    upsample_frames,
)

WIDTH, HEIGHT = 6, 4
EPS = SimulatorConfig().log_eps


def uniform(value: float, dtype=np.uint8) -> np.ndarray:
    return np.full((HEIGHT, WIDTH), value, dtype)


def expected_step_times(low: float, high: float, threshold: float, t0: int, t1: int) -> list[int]:
    change = abs(math.log(high + EPS) - math.log(low + EPS))
    count = math.floor(change / threshold)
    return [t0 + int(k * threshold / change * (t1 - t0) + 0.5) for k in range(1, count + 1)]


# ----------------------------------------------------------------- simulator
def test_first_frame_only_sets_the_reference():
    simulator = EventSimulator(WIDTH, HEIGHT)
    assert len(simulator.feed(uniform(100), 0)) == 0


def test_step_up_gives_four_on_events_per_pixel_at_interpolated_times():
    simulator = EventSimulator(WIDTH, HEIGHT)
    simulator.feed(uniform(100), 1_000)
    events = simulator.feed(uniform(200), 11_000)
    assert math.floor(math.log(2) / 0.15) == 4
    times = expected_step_times(100, 200, 0.15, 1_000, 11_000)
    assert len(times) == 4
    assert len(events) == 4 * WIDTH * HEIGHT
    assert np.all(events.p == 1)
    for x in range(WIDTH):
        for y in range(HEIGHT):
            pixel = events.events[(events.x == x) & (events.y == y)]
            assert pixel["t"].tolist() == times
    assert np.all(np.diff(events.t) >= 0)


def test_step_down_gives_four_off_events_per_pixel():
    simulator = EventSimulator(WIDTH, HEIGHT)
    simulator.feed(uniform(200.0, np.float64), 0)
    events = simulator.feed(uniform(100.0, np.float64), 10_000)
    assert len(events) == 4 * WIDTH * HEIGHT
    assert np.all(events.p == 0)
    pixel = events.events[(events.x == 2) & (events.y == 1)]
    assert pixel["t"].tolist() == expected_step_times(100, 200, 0.15, 0, 10_000)


def test_step_back_returns_every_event_and_timestamps_tie_in_pixel_order():
    simulator = EventSimulator(WIDTH, HEIGHT)
    simulator.feed(uniform(100), 0)
    simulator.feed(uniform(200), 10_000)
    back = simulator.feed(uniform(100), 20_000)
    # The reference sits 4 thresholds above the start: the way back crosses 4 levels.
    assert len(back) == 4 * WIDTH * HEIGHT
    assert np.all(back.p == 0)
    first = back.events[: WIDTH * HEIGHT]
    assert len(set(first["t"].tolist())) == 1
    assert (first["y"].astype(int) * WIDTH + first["x"]).tolist() == list(range(WIDTH * HEIGHT))


def test_static_scene_gives_no_events():
    rng = np.random.default_rng(3)
    frame = rng.integers(0, 256, (HEIGHT, WIDTH)).astype(np.uint8)
    simulator = EventSimulator(WIDTH, HEIGHT)
    total = sum(len(simulator.feed(frame, k * 1000)) for k in range(5))
    assert total == 0


def test_separate_thresholds_are_honoured():
    config = SimulatorConfig(threshold_pos=0.3, threshold_neg=0.1)
    simulator = EventSimulator(WIDTH, HEIGHT, config)
    simulator.feed(uniform(100), 0)
    up = simulator.feed(uniform(200), 10_000)
    assert len(up) == math.floor(math.log(2) / 0.3) * WIDTH * HEIGHT  # 2 per pixel
    fresh = EventSimulator(WIDTH, HEIGHT, config)
    fresh.feed(uniform(200), 0)
    down = fresh.feed(uniform(100), 10_000)
    assert len(down) == math.floor(math.log(2) / 0.1) * WIDTH * HEIGHT  # 6 per pixel
    assert np.all(down.p == 0)


def test_refractory_period_suppresses_events_inside_the_dead_time():
    # The four crossings are ~2.2 ms apart; a 3 ms dead time keeps the 1st and 3rd.
    simulator = EventSimulator(WIDTH, HEIGHT, SimulatorConfig(refractory_us=3_000))
    simulator.feed(uniform(100), 0)
    events = simulator.feed(uniform(200), 10_000)
    times = expected_step_times(100, 200, 0.15, 0, 10_000)
    pixel = events.events[(events.x == 0) & (events.y == 0)]
    assert pixel["t"].tolist() == [times[0], times[2]]
    # The reference still moved by all four crossings: holding the level emits nothing more.
    assert len(simulator.feed(uniform(200), 20_000)) == 0


def test_same_seed_same_output_with_noise_and_mismatch():
    config = SimulatorConfig(threshold_sigma=0.05, shot_noise_rate_hz=500.0, refractory_us=50, seed=7)
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (HEIGHT, WIDTH)).astype(np.uint8) for _ in range(4)]
    stamps = [0, 5_000, 10_000, 15_000]
    first = simulate_frames(frames, stamps, config=config)
    second = simulate_frames(frames, stamps, config=config)
    assert len(first) > 0
    assert np.array_equal(first.events, second.events)
    other = simulate_frames(frames, stamps, config=config.replace(seed=8))
    assert not np.array_equal(first.events, other.events)


def test_shot_noise_rate_matches_the_config():
    config = SimulatorConfig(shot_noise_rate_hz=20.0)
    simulator = EventSimulator(50, 40, config)
    frame = np.full((40, 50), 80, np.uint8)
    simulator.feed(frame, 0)
    events = simulator.feed(frame, 1_000_000)
    expected = 20.0 * 50 * 40
    assert abs(len(events) - expected) < 5 * math.sqrt(expected)
    assert events.t.min() > 0 and events.t.max() <= 1_000_000
    assert 0.4 < events.p.mean() < 0.6


def test_threshold_mismatch_spreads_event_counts():
    config = SimulatorConfig(threshold_sigma=0.04, seed=1)
    simulator = EventSimulator(40, 30, config)
    simulator.feed(np.full((30, 40), 50, np.uint8), 0)
    events = simulator.feed(np.full((30, 40), 250, np.uint8), 10_000)
    per_pixel = np.bincount(events.y.astype(int) * 40 + events.x, minlength=1200)
    assert per_pixel.min() < per_pixel.max()


def test_events_lie_on_a_moving_edge_and_are_sorted():
    width, height = 32, 8
    frames, stamps = [], []
    for k in range(6):
        frame = np.full((height, width), 40, np.uint8)
        frame[:, : 10 + 2 * k] = 200
        frames.append(frame)
        stamps.append(k * 4_000)
    events = simulate_frames(frames, stamps)
    assert np.all(np.diff(events.t) >= 0)
    assert set(np.unique(events.x).tolist()) == set(range(10, 20))
    assert np.all(events.p == 1)
    # The edge advances: the pixels it reaches later fire later.
    first_time = {x: events.t[events.x == x].min() for x in range(10, 20)}
    assert all(first_time[x] <= first_time[x + 1] for x in range(10, 19))


def test_uint8_and_float_frames_give_the_same_events():
    # 8-bit frames take log intensities from a table; the values must match np.log exactly.
    rng = np.random.default_rng(11)
    frames = [rng.integers(0, 256, (HEIGHT, WIDTH)).astype(np.uint8) for _ in range(3)]
    stamps = [0, 3_000, 6_000]
    from_bytes = simulate_frames(frames, stamps)
    from_floats = simulate_frames([f.astype(np.float32) for f in frames], stamps)
    assert len(from_bytes) > 0
    assert np.array_equal(from_bytes.events, from_floats.events)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    num_frames=st.integers(2, 6),
    threshold_pos=st.floats(0.05, 0.5),
    threshold_neg=st.floats(0.05, 0.5),
)
def test_events_integrate_to_the_log_intensity_change(seed, num_frames, threshold_pos, threshold_neg):
    # Without a refractory period, ON x C_on - OFF x C_off tracks each pixel's log change
    # to within one threshold, whatever the frames.
    rng = np.random.default_rng(seed)
    frames = [rng.integers(0, 256, (3, 5)).astype(np.uint8) for _ in range(num_frames)]
    config = SimulatorConfig(threshold_pos=threshold_pos, threshold_neg=threshold_neg)
    events = simulate_frames(frames, [k * 1_000 for k in range(num_frames)], config=config)
    assert np.all(np.diff(events.t) >= 0)
    assert events.t.size == 0 or (events.t.min() > 0 and events.t.max() <= (num_frames - 1) * 1_000)
    pixel = events.y.astype(np.int64) * 5 + events.x
    on = np.bincount(pixel[events.p == 1], minlength=15).reshape(3, 5)
    off = np.bincount(pixel[events.p == 0], minlength=15).reshape(3, 5)
    change = np.log(frames[-1] + EPS) - np.log(frames[0] + EPS)
    residual = change - (on * threshold_pos - off * threshold_neg)
    assert np.all(residual < threshold_pos + 1e-9) and np.all(residual > -threshold_neg - 1e-9)


def test_threaded_rows_give_the_same_events(monkeypatch):
    import siamevent.simulator.esim as esim

    rng = np.random.default_rng(2)
    frames = [rng.integers(0, 256, (37, 23)).astype(np.uint8) for _ in range(3)]
    stamps = [0, 2_000, 4_000]
    config = SimulatorConfig(refractory_us=300, threshold_sigma=0.02)
    serial = simulate_frames(frames, stamps, config=config)
    monkeypatch.setattr(esim, "PIXELS_PER_THREAD", 1)
    threaded = simulate_frames(frames, stamps, config=config)
    assert len(serial) > 0
    assert np.array_equal(serial.events, threaded.events)


def test_frame_size_change_names_the_frame():
    simulator = EventSimulator(WIDTH, HEIGHT)
    simulator.feed(uniform(10), 0)
    with pytest.raises(SimulationError, match="frame 1: size 5x4"):
        simulator.feed(np.zeros((HEIGHT, WIDTH - 1), np.uint8), 10)


@pytest.mark.parametrize("t_next", [0, -5])
def test_timestamps_must_increase(t_next):
    simulator = EventSimulator(WIDTH, HEIGHT)
    simulator.feed(uniform(10), 0)
    with pytest.raises(SimulationError, match="frame 1: timestamp"):
        simulator.feed(uniform(20), t_next)


def test_colour_frame_is_rejected_by_feed_and_accepted_by_simulate_frames():
    colour = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    with pytest.raises(SimulationError, match="to_grayscale"):
        EventSimulator(WIDTH, HEIGHT).feed(colour, 0)
    brighter = colour.copy()
    brighter[..., 1] = 200
    events = simulate_frames([colour, brighter], [0, 1_000])
    assert len(events) > 0 and np.all(events.p == 1)


def test_to_grayscale_weights_bgr_like_opencv():
    frame = np.zeros((2, 2, 3), np.float64)
    frame[..., 2] = 100.0  # red
    assert np.allclose(to_grayscale(frame), 29.9)
    assert to_grayscale(frame.astype(np.uint8)).tolist() == [[30, 30], [30, 30]]
    with pytest.raises(SimulationError, match="shape"):
        to_grayscale(np.zeros((2, 2, 2)))


def test_negative_or_nan_intensity_is_rejected():
    simulator = EventSimulator(WIDTH, HEIGHT)
    bad = uniform(1.0, np.float32)
    bad[0, 0] = np.nan
    with pytest.raises(SimulationError, match="frame 0: intensities"):
        simulator.feed(bad, 0)


def test_simulate_frames_checks_counts():
    frames = [uniform(10), uniform(20)]
    with pytest.raises(SimulationError, match="3 timestamps but only 2 frames"):
        simulate_frames(frames, [0, 1, 2])
    with pytest.raises(SimulationError, match="more frames"):
        simulate_frames(frames, [0])


def test_config_rejects_impossible_values():
    with pytest.raises(ConfigError, match="threshold_pos"):
        SimulatorConfig(threshold_pos=0.0)
    with pytest.raises(ConfigError, match="refractory_us"):
        SimulatorConfig.from_dict({"refractory_us": -1})
    with pytest.raises(ConfigError, match="unknown key"):
        SimulatorConfig.from_dict({"threshold": 0.2})


def test_long_frame_interval_uses_the_comparison_sort_path():
    simulator = EventSimulator(WIDTH, HEIGHT)
    simulator.feed(uniform(100), 0)
    events = simulator.feed(uniform(200), 10_000_000)
    assert len(events) == 4 * WIDTH * HEIGHT
    assert np.all(np.diff(events.t) >= 0)
    assert events.t[0] == expected_step_times(100, 200, 0.15, 0, 10_000_000)[0]


# ----------------------------------------------------------------- upsampling
def textured(width: int, height: int, shift_x: float = 0.0, seed: int = 0) -> np.ndarray:
    """A smooth random texture translated by ``shift_x`` pixels (content moves right)."""
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.uniform(0, 255, (height, width + 40)).astype(np.float32), (0, 0), 2.5)
    base = cv2.normalize(base, None, 20, 235, cv2.NORM_MINMAX)
    warp = np.float32([[1, 0, shift_x - 20], [0, 1, 0]])
    shifted = cv2.warpAffine(base, warp, (width + 40, height), flags=cv2.INTER_LINEAR)
    return np.rint(shifted[:, 20 : 20 + width]).astype(np.uint8)


def test_should_upsample_and_default_fps():
    assert DEFAULT_UPSAMPLE_FPS == 240.0
    assert should_upsample(10.0) and should_upsample(30.0)
    assert not should_upsample(240.0) and not should_upsample(100.0)
    assert should_upsample(150.0, threshold=200.0)


@pytest.mark.parametrize("method", ["dis", "farneback"])
def test_upsampled_midpoint_follows_the_motion(method):
    shift = 6.0
    frame0, frame1 = textured(96, 64), textured(96, 64, shift)
    out = list(upsample_frames([frame0, frame1], [0, 25_000], target_fps=240.0, method=method))
    # 25 ms at 240 fps is 6 steps: the two originals and 5 interpolated frames.
    assert [t for _, t, _ in out] == [0, 4167, 8333, 12500, 16667, 20833, 25000]
    assert [o for _, _, o in out] == [True] + [False] * 5 + [True]
    assert out[0][0] is frame0 and out[-1][0] is frame1
    middle = out[3][0].astype(np.float64)
    truth = textured(96, 64, shift / 2).astype(np.float64)
    cross_fade = 0.5 * (frame0.astype(np.float64) + frame1)
    inner = np.s_[8:-8, 12:-12]
    flow_error = np.abs(middle - truth)[inner].mean()
    fade_error = np.abs(cross_fade - truth)[inner].mean()
    assert flow_error < 0.35 * fade_error


def test_upsampling_keeps_colour_and_dtype():
    gray0, gray1 = textured(48, 32), textured(48, 32, 3.0)
    colour0 = np.dstack([gray0, gray0 // 2, 255 - gray0])
    colour1 = np.dstack([gray1, gray1 // 2, 255 - gray1])
    out = list(upsample_frames([colour0, colour1], [0, 10_000], target_fps=200.0))
    assert len(out) == 3
    middle = out[1][0]
    assert middle.shape == (32, 48, 3) and middle.dtype == np.uint8
    assert np.abs(middle[..., 2].astype(int) + middle[..., 0] - 255).max() <= 2


def test_interpolate_between_matches_the_upsampler():
    frame0, frame1 = textured(40, 30), textured(40, 30, 2.0)
    middles = interpolate_between(frame0, frame1, [0.25, 0.5, 0.75])
    stream = upsample_frames([frame0, frame1], [0, 4_000], target_fps=1_000.0)
    upsampled = [f for f, _, original in stream if not original]
    assert len(middles) == len(upsampled) == 3
    assert all(np.array_equal(a, b) for a, b in zip(middles, upsampled))
    with pytest.raises(SimulationError, match="same size"):
        interpolate_between(frame0, frame1[:5], [0.5])


def test_upsampling_leaves_fast_video_alone_and_checks_input():
    frames = [textured(32, 24, s) for s in (0, 1, 2)]
    out = list(upsample_frames(frames, [0, 4_000, 8_000], target_fps=240.0))
    assert [o for _, _, o in out] == [True, True, True]
    with pytest.raises(SimulationError, match="frame 1: timestamp"):
        list(upsample_frames(frames, [0, 0, 8_000]))
    with pytest.raises(SimulationError, match="frame 1 has shape"):
        list(upsample_frames([frames[0], frames[1][:, :10]], [0, 100_000]))
    with pytest.raises(ConfigError, match="method"):
        list(upsample_frames(frames, [0, 1, 2], method="lucas"))


def test_upsampled_events_spread_over_the_interval_and_fill_holes(shared_data: Path):
    # Frames 27-28 of this 10 fps sequence move by ~7 px (median DIS flow).
    folder = shared_data / "frames" / "uav123_10fps_building5" / "img"
    frames = [cv2.imread(str(folder / f"{k:06d}.jpg"), cv2.IMREAD_GRAYSCALE) for k in (27, 28)]
    stamps = [0, 100_000]
    direct = simulate_frames(frames, stamps)
    upsampled = list(upsample_frames(frames, stamps))
    assert len(upsampled) == 25
    smooth = simulate_frames([f for f, _, _ in upsampled], [t for _, t, _ in upsampled])
    # Straight from frame to frame, a pixel whose log change is between C and 2C fires once,
    # late in the interval: events bunch towards the frame times.
    assert np.mean(direct.t < 50_000) < 0.35
    assert np.mean(smooth.t < 50_000) > 0.42

    def pixels_fired(stream):
        return len(np.unique(stream.y.astype(np.int64) * stream.width + stream.x))

    # The swept edges fire along their whole path, not only at their two end positions.
    assert pixels_fired(smooth) > 1.3 * pixels_fired(direct)


# ----------------------------------------------------------------- edge init
def rectangle_scene(width=80, height=60, box=(25, 15, 30, 20)) -> np.ndarray:
    frame = np.full((height, width), 60, np.uint8)
    x, y, w, h = box
    frame[y : y + h, x : x + w] = 190
    return frame


def test_target_edge_events_lie_on_all_four_sides_of_the_target():
    box = (25, 15, 30, 20)
    events = target_edge_events(rectangle_scene(), box, t_us=50_000)
    assert len(events) > 0
    assert events.t.min() > 40_000 and events.t.max() <= 50_000
    assert np.all(np.diff(events.t) >= 0)
    x, y = events.x.astype(int), events.y.astype(int)
    on_border = ((np.abs(x - 25) <= 1) | (np.abs(x - 55) <= 1)) & (y >= 14) & (y <= 36)
    on_border |= ((np.abs(y - 15) <= 1) | (np.abs(y - 35) <= 1)) & (x >= 24) & (x <= 56)
    assert on_border.all()
    for side in (np.abs(x - 25) <= 1, np.abs(x - 55) <= 1, np.abs(y - 15) <= 1, np.abs(y - 35) <= 1):
        assert side.sum() >= 10
    # Horizontal motion fires the vertical sides first, then vertical motion the horizontal ones.
    first_half = events.t <= 45_000
    assert (np.abs(x - 25) <= 1)[first_half].sum() > 0
    assert not ((np.abs(y - 15) <= 1) & (x > 27) & (x < 53))[first_half].any()


def test_target_edge_events_shift_scales_with_the_target():
    frame = rectangle_scene()
    small = target_edge_events(frame, (25, 15, 30, 20), shift_fraction=0.01)
    large = target_edge_events(frame, (25, 15, 30, 20), shift_fraction=0.04)
    assert len(large) > len(small)
    with pytest.raises(SimulationError, match="duration_us"):
        target_edge_events(frame, (25, 15, 30, 20), duration_us=4)


def test_a_directed_sweep_moves_in_a_straight_line_and_fires_the_polarities_of_that_motion():
    from siamevent.simulator.edge_init import camera_path

    path = camera_path(1.0, 4, direction=(3.0, 4.0))
    assert len(path) == 9 and path[-1] == pytest.approx((1.2, 1.6))  # 2 x 1 px along (0.6, 0.8)
    frame = rectangle_scene()
    box = (25, 15, 30, 20)
    right = target_edge_events(frame, box, min_shift_px=2.0, direction=(1.0, 0.0))
    left = target_edge_events(frame, box, min_shift_px=2.0, direction=(-1.0, 0.0))
    x, y = right.x.astype(int), right.y.astype(int)
    assert not ((y >= 14) & (y <= 16) & (x > 29) & (x < 51)).any()  # edges along the motion stay silent
    # The bright rectangle's leading side brightens as it moves right, the trailing one darkens;
    # moving left swaps them.
    leading, trailing = (x >= 55) & (x <= 58), (x >= 25) & (x <= 28)
    assert right.p[leading].min() > 0 and right.p[trailing].max() <= 0
    lx = left.x.astype(int)
    assert left.p[(lx >= 22) & (lx <= 25)].min() > 0
    with pytest.raises(SimulationError, match="direction"):
        camera_path(1.0, 4, direction=(0.0, 0.0))


def test_min_shift_px_is_a_floor_under_the_sweep_of_small_targets():
    from siamevent.simulator.edge_init import sweep_length

    assert sweep_length(30, 20) == pytest.approx(0.5)
    assert sweep_length(30, 20, min_shift_px=2.0) == 2.0
    assert sweep_length(300, 200, min_shift_px=2.0) == pytest.approx(5.0)  # large targets keep the paper's
    frame = rectangle_scene()
    paper = target_edge_events(frame, (25, 15, 30, 20))
    floored = target_edge_events(frame, (25, 15, 30, 20), min_shift_px=2.0)
    assert len(floored) > len(paper)
    x = floored.x.astype(int)
    assert ((x >= 25) & (x <= 28)).sum() > 0 and ((x >= 55) & (x <= 58)).sum() > 0  # both sides, a band wide
    np.testing.assert_array_equal(target_edge_events(frame, (25, 15, 30, 20), min_shift_px=0.3).events,
                                  paper.events)  # a floor below 0.01 (w + h) changes nothing
    with pytest.raises(SimulationError, match="min_shift_px"):
        target_edge_events(frame, (25, 15, 30, 20), min_shift_px=float("nan"))


# ----------------------------------------------------------------- blur
def test_merge_frames_averages_and_keeps_dtype():
    frames = [np.full((2, 3), v, np.uint8) for v in (10, 20, 31)]
    merged = merge_frames(frames)
    assert merged.dtype == np.uint8 and merged.tolist() == [[20] * 3] * 2
    assert merge_frames([np.ones((2, 2), np.float32), np.zeros((2, 2), np.float32)])[0, 0] == 0.5
    with pytest.raises(SimulationError, match="frame 1 has shape"):
        merge_frames([np.zeros((2, 2)), np.zeros((3, 2))])


def test_rolling_merger_matches_merge_frames_over_a_window():
    rng = np.random.default_rng(5)
    frames = [rng.integers(0, 256, (5, 4, 3)).astype(np.uint8) for _ in range(11)]
    merger = RollingMerger(4)
    for k, frame in enumerate(frames):
        merger.push(frame)
        window = frames[max(0, k - 3) : k + 1]
        assert len(merger) == len(window)
        assert np.array_equal(merger.merged(), merge_frames(window))
    with pytest.raises(SimulationError, match="no frame pushed"):
        RollingMerger(2).merged()
