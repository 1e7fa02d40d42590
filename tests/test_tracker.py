"""The online SiamEvent tracker: config, search core, edge detector, windows and robustness."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from siamevent.crops import embed_region
from siamevent.errors import CheckpointError, ConfigError, TrackingError
from siamevent.events import EventStream
from siamevent.geometry import search_region_size, target_region_size
from siamevent.models import SiamEventNet
from siamevent.tracking import pretrained
from siamevent.tracking.config import TrackerConfig, tracker_preset
from siamevent.tracking.edge_detector import EdgeDetector, count_region_events, edge_threshold
from siamevent.tracking.siamese_core import SiameseLocator
from siamevent.tracking.siamevent_tracker import SiamEventTracker
from siamevent.training.config import ModelConfig

WIDTH, HEIGHT = 128, 96
#: the smallest crops the backbone accepts: a 6x6 response, cheap enough for tests
SMALL_MODEL = ModelConfig(representation="count2", exemplar_size=87, instance_size=127, width_mult=0.25)


def moving_square(num_steps: int = 6, step_us: int = 20_000, speed_px: float = 3.0,
                  start=(40.0, 30.0), size: int = 20, seed: int = 0):
    """Events on the outline of a square moving right; returns (stream, boxes, timestamps)."""
    rng = np.random.default_rng(seed)
    xs, ys, ts, ps = [], [], [], []
    boxes, stamps = [], []
    for k in range(num_steps + 1):
        t_k = k * step_us
        x0, y0 = start[0] + speed_px * k, start[1]
        boxes.append((x0, y0, size, size))
        stamps.append(t_k)
        if k == 0:
            t_lo = -step_us
        else:
            t_lo = (k - 1) * step_us
        edge = np.arange(size)
        outline_x = np.concatenate([x0 + edge, x0 + edge, np.full(size, x0), np.full(size, x0 + size - 1)])
        outline_y = np.concatenate([np.full(size, y0), np.full(size, y0 + size - 1), y0 + edge, y0 + edge])
        reps = 3
        xs.append(np.repeat(outline_x, reps))
        ys.append(np.repeat(outline_y, reps))
        ts.append(rng.integers(t_lo + 1, t_k + 1, size=len(outline_x) * reps))
        ps.append(rng.integers(0, 2, size=len(outline_x) * reps))
    x, y, t, p = (np.concatenate(a) for a in (xs, ys, ts, ps))
    order = np.argsort(t, kind="stable")
    stream = EventStream.from_arrays(np.rint(x[order]), np.rint(y[order]), t[order], p[order], WIDTH, HEIGHT)
    return stream, np.array(boxes, dtype=np.float64), np.array(stamps, dtype=np.int64)


def make_tracker(model_config: ModelConfig = SMALL_MODEL, **overrides) -> SiamEventTracker:
    torch.manual_seed(0)
    net = SiamEventNet(model_config)
    return SiamEventTracker(net, model_config, tracker_preset("paper", **overrides))


class ForwardCounter:
    """Counts calls of the backbone's forward (template and search alike)."""

    def __init__(self, tracker: SiamEventTracker):
        self.calls = 0
        backbone = tracker.net.backbone
        original = backbone.forward

        def counted(x):
            self.calls += 1
            return original(x)

        backbone.forward = counted


@pytest.fixture(scope="module")
def square():
    return moving_square()


# ------------------------------------------------------------------ config
def test_presets_hold_the_paper_constants():
    paper = tracker_preset("paper")
    assert (paper.num_scales, paper.scale_step, paper.scale_penalty, paper.scale_lr) == (3, 1.0375, 0.9745, 0.59)
    assert paper.window_influence == 0.176 and paper.response_upsample == 16
    assert paper.edge_detector and paper.edge_init and paper.edge_ratio == 0.05
    assert paper.window_mode == "since_last"
    assert paper.max_search_density == 0 and paper.min_peak_logit is None
    fast = tracker_preset("fast")
    assert (fast.num_scales, fast.max_search_density, fast.min_peak_logit) == (1, 0.15, None)
    assert tracker_preset("fast", backend="onnx").backend == "onnx"


def test_config_rejects_unknown_keys_and_bad_values():
    with pytest.raises(ConfigError, match="unknown key"):
        TrackerConfig.from_dict({"num_scale": 3})
    with pytest.raises(ConfigError, match="window_mode"):
        TrackerConfig.from_dict({"window_mode": "sometimes"})
    with pytest.raises(ConfigError, match="scale_lr"):
        TrackerConfig(scale_lr=1.5)
    with pytest.raises(ConfigError, match="unknown tracker preset"):
        tracker_preset("slow")


# ------------------------------------------------------------------ core
class PeakBranches:
    """Branches stand-in: responses are fixed maps, one per scale (no network)."""

    def __init__(self, maps: np.ndarray):
        self.maps = maps.astype(np.float32)

    def template(self, z):
        return z

    def responses(self, template_features, x):
        return self.maps[: len(x)]


def peak_map(row: int, col: int, size: int = 17, height: float = 1.0) -> np.ndarray:
    yy, xx = np.mgrid[:size, :size]
    return height * np.exp(-((yy - row) ** 2 + (xx - col) ** 2) / 2.0)


def test_locator_maps_the_peak_back_to_sensor_pixels():
    # Peak 4 cells right and 2 cells up of the centre of a 17x17 map: with stride 8
    # that is (32, -16) instance pixels; the search region is 510 x 255 sensor pixels
    # for 255 instance pixels, i.e. 2 and 1 sensor pixels per instance pixel.
    cfg = TrackerConfig(num_scales=1, window_influence=0.0)
    locator = SiameseLocator(PeakBranches(peak_map(6, 12)[None]), cfg, 127, 255)
    locator.set_template(np.zeros((1, 2, 127, 127), np.float32))
    loc = locator.locate(np.zeros((1, 2, 255, 255), np.float32), (300.0, 200.0), (40.0, 30.0), (510.0, 255.0))
    assert loc.center[0] == pytest.approx(300.0 + 64.0, abs=1.0)
    assert loc.center[1] == pytest.approx(200.0 - 16.0, abs=0.5)
    assert loc.target_size == (40.0, 30.0)
    assert loc.scale_index == 0


def test_locator_scale_penalty_and_learning_rate():
    cfg = tracker_preset("paper", window_influence=0.0)
    centre = peak_map(8, 8)
    # Scale 0 peaks 1% higher than the unit scale: the 0.9745 penalty keeps the unit scale.
    close = np.stack([1.01 * centre, centre, 0.5 * centre])
    locator = SiameseLocator(PeakBranches(close), cfg, 127, 255)
    locator.set_template(np.zeros((2, 127, 127), np.float32))
    search = np.zeros((3, 2, 255, 255), np.float32)
    assert locator.locate(search, (50, 50), (20, 20), (80, 80)).scale_index == 1
    # Scale 0 peaks 10% higher: it wins, and the size moves 59% of the way to it.
    locator.branches = PeakBranches(np.stack([1.1 * centre, centre, 0.5 * centre]))
    loc = locator.locate(search, (50, 50), (20, 20), (80, 80))
    assert loc.scale_index == 0
    expected = 20 * ((1 - 0.59) + 0.59 / 1.0375)
    assert loc.target_size == pytest.approx((expected, expected))
    assert loc.center == pytest.approx((50.0, 50.0), abs=0.2)  # half an upsampled cell


def test_locator_cosine_window_pulls_toward_the_centre():
    flat_peaks = peak_map(8, 8) + peak_map(8, 14, height=1.02)
    without = SiameseLocator(PeakBranches(flat_peaks[None]), TrackerConfig(num_scales=1, window_influence=0.0), 127, 255)
    with_window = SiameseLocator(PeakBranches(flat_peaks[None]), TrackerConfig(num_scales=1), 127, 255)
    for locator in (without, with_window):
        locator.set_template(np.zeros((2, 127, 127), np.float32))
    args = (np.zeros((1, 2, 255, 255), np.float32), (100, 100), (20, 20), (255, 255))
    assert without.locate(*args).center[0] > 140  # the slightly higher, off-centre peak
    assert with_window.locate(*args).center[0] == pytest.approx(100, abs=2)


def test_locator_clamps_to_the_sensor():
    locator = SiameseLocator(PeakBranches(peak_map(8, 16)[None]), TrackerConfig(num_scales=1, window_influence=0.0), 127, 255)
    locator.set_template(np.zeros((2, 127, 127), np.float32))
    loc = locator.locate(np.zeros((1, 2, 255, 255), np.float32), (95, 50), (300, 20), (400, 400), (100, 80))
    assert loc.center[0] == 100.0 and loc.target_size == (100.0, 20.0)


def test_locator_rejects_wrong_shapes():
    locator = SiameseLocator(PeakBranches(peak_map(8, 8)[None]), TrackerConfig(num_scales=1), 127, 255)
    with pytest.raises(TrackingError, match="set_template"):
        locator.locate(np.zeros((1, 2, 255, 255)), (0, 0), (1, 1), (1, 1))
    with pytest.raises(TrackingError, match="template tensor"):
        locator.set_template(np.zeros((2, 100, 100)))
    locator.set_template(np.zeros((2, 127, 127)))
    with pytest.raises(TrackingError, match="one per scale"):
        locator.locate(np.zeros((3, 2, 255, 255)), (0, 0), (1, 1), (1, 1))


# ------------------------------------------------------------------ embedding
def test_search_tensors_equal_embedding_each_scale_alone(square):
    stream, boxes, ts = square
    tracker = make_tracker()
    tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    window = tracker.window(stream, int(ts[0]), int(ts[1]))
    size = search_region_size(*tracker._size, 87, 127)
    tensors = tracker.search_tensors(window, size, int(ts[0]), int(ts[1]))
    for i, scale in enumerate(tracker.locator.scales):
        alone = embed_region(tracker.embedder, window, *tracker._center, size[0] * scale, size[1] * scale,
                             127, int(ts[0]), int(ts[1]))
        # float32 rounding of grid_sample's normalised coordinates differs with the grid size
        np.testing.assert_allclose(tensors[i], alone, rtol=1e-4, atol=1e-4)


# ------------------------------------------------------------------ edge detector
def test_edge_detector_threshold_is_five_percent_of_the_region():
    # 20 x 20 target: region (10 + 30) x (10 + 30) = 40 x 40 = 1600 px -> T = 80
    assert edge_threshold(20, 20, 0.05) == pytest.approx(80.0)
    xs = np.arange(80) % 40 + 20
    stream = EventStream.from_arrays(xs, np.full(80, 30), np.arange(80), np.ones(80), WIDTH, HEIGHT)
    assert count_region_events(stream, 40, 30, 40, 40) == 80
    detector = EdgeDetector(0.05)
    assert detector.is_static(stream, (40, 30), (20, 20))  # 80 <= 80: pause
    more = EventStream.from_arrays(np.append(xs, 40), np.full(81, 30), np.arange(81), np.ones(81), WIDTH, HEIGHT)
    assert not detector.is_static(more, (40, 30), (20, 20))
    assert count_region_events(stream, 200, 200, 40, 40) == 0


def test_edge_detector_skips_all_network_work(square):
    stream, boxes, ts = square
    tracker = make_tracker()
    counter = ForwardCounter(tracker)
    tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    assert counter.calls == 1  # the template
    before = tracker.box
    # 5 events in the target region: far below 5% of its 1600 px.
    sparse = EventStream.from_arrays([45, 46, 47, 48, 49], [30] * 5, np.arange(1, 6) + ts[0], [1] * 5, WIDTH, HEIGHT)
    embed_calls = []
    tracker.embedder = lambda *a, **k: embed_calls.append(1)
    assert tracker.update(sparse, int(ts[0]) + 10) == before
    assert counter.calls == 1 and not embed_calls
    assert tracker.num_skipped == 1


def test_dense_window_runs_the_network(square):
    stream, boxes, ts = square
    tracker = make_tracker()
    counter = ForwardCounter(tracker)
    tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    tracker.update(tracker.window(stream, int(ts[0]), int(ts[1])), int(ts[1]))
    assert counter.calls == 2 and tracker.num_skipped == 0


# ------------------------------------------------------------------ windows
def test_window_modes(square):
    stream, _, ts = square
    since_last = make_tracker().window(stream, 20_000, 40_000)
    assert since_last.t.min() > 20_000 and since_last.t.max() <= 40_000
    duration = make_tracker(window_mode="duration", window_duration_us=5_000).window(stream, 20_000, 40_000)
    assert duration.t.min() > 35_000 and duration.t.max() <= 40_000
    count = make_tracker(window_mode="count", window_event_count=100).window(stream, 20_000, 40_000)
    assert len(count) == 100 and count.t.max() <= 40_000
    assert np.array_equal(count.events, stream.events[np.searchsorted(stream.t, 40_000, "right") - 100:][:100])
    template = make_tracker(template_window_us=10_000).init_events(stream, 20_000)
    assert template.t.min() > 10_000 and template.t.max() <= 20_000


def test_search_density_cap_keeps_the_latest_events(square):
    stream, boxes, ts = square
    window = make_tracker().window(stream, int(ts[0]), int(ts[1]))
    uncapped = make_tracker()
    uncapped.init(uncapped.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    search_size = search_region_size(*uncapped._size, uncapped.exemplar_size, uncapped.instance_size)
    same, t0 = uncapped.cap_search_density(window, search_size, int(ts[0]))
    assert same is window and t0 == int(ts[0])
    capped = make_tracker(max_search_density=0.01)
    capped.init(capped.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    kept, t0 = capped.cap_search_density(window, search_size, int(ts[0]))
    scale = max(capped.locator.scales)
    limit = int(0.01 * search_size[0] * scale * search_size[1] * scale)
    assert 0 < limit < len(window)
    assert count_region_events(kept, *capped._center, search_size[0] * scale, search_size[1] * scale) == limit
    assert np.array_equal(kept.events, window.events[len(window) - len(kept):])
    assert kept.t_first - 1 == t0 > int(ts[0])
    box = capped.update(window, int(ts[1]))
    assert np.all(np.isfinite(box))
    with pytest.raises(ConfigError, match="max_search_density"):
        tracker_preset("paper", max_search_density=-1.0)


def test_search_reach_takes_earlier_events_only_while_the_window_is_under_the_cap(square):
    stream, boxes, ts = square
    t_prev, t_now, reach = int(ts[2]), int(ts[3]), 50_000
    plain = make_tracker(max_search_density=2.0).window(stream, t_prev, t_now)
    sparse = make_tracker(max_search_density=2.0, search_reach_us=reach)
    sparse.init(sparse.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    reached = sparse.window(stream, t_prev, t_now)
    assert t_now - reach < reached.t.min() < t_prev
    np.testing.assert_array_equal(reached.events[len(reached) - len(plain):], plain.events)
    dense = make_tracker(max_search_density=0.001, search_reach_us=reach)
    dense.init(dense.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    np.testing.assert_array_equal(dense.window(stream, t_prev, t_now).events, plain.events)

    # consecutive windows take the earlier events from the previous window: the same events as a read
    follow = make_tracker(max_search_density=2.0, search_reach_us=reach)
    follow.init(follow.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    for t0, t1 in zip(ts[:-1], ts[1:]):
        window = follow.window(stream, int(t0), int(t1))
        np.testing.assert_array_equal(window.events, stream.slice_time_right_closed(int(t1) - reach, int(t1)).events)
        follow.update(window, int(t1))

    seen = []
    original = sparse.search_tensors
    sparse.search_tensors = lambda events, size, t0, t1: seen.append((events, t0)) or original(events, size, t0, t1)
    sparse.place(tuple(boxes[2]), t_prev)
    sparse.update(reached, t_now)
    events, t0 = seen[-1]
    assert len(events) == len(reached) and t0 == t_now - reach  # the search saw the earlier events
    before = sparse.box
    sparse.place(before, t_now)
    older = stream.slice_time_right_closed(t_now - reach, t_now)  # nothing after t_now: a static window
    assert sparse.update(older, t_now + 20_000) == before and sparse.num_skipped == 1  # the detector judged it


def test_search_reach_acts_only_with_since_last_windows_and_a_cap(square):
    stream, boxes, ts = square
    assert tracker_preset("fast").reach_us == 300_000
    # the fast preset without its cap (a documented --tracker-set) stays valid: the reach has nothing to fill
    assert tracker_preset("fast", max_search_density=0).reach_us == 0
    assert tracker_preset("fast", window_mode="duration").reach_us == 0
    uncapped = make_tracker(search_reach_us=50_000)
    uncapped.init(uncapped.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    np.testing.assert_array_equal(uncapped.window(stream, int(ts[2]), int(ts[3])).events,
                                  make_tracker().window(stream, int(ts[2]), int(ts[3])).events)
    with pytest.raises(ConfigError, match="search_reach_us must be >= 0"):
        tracker_preset("fast", search_reach_us=-1)


def test_low_peak_logit_holds_the_box(square):
    stream, boxes, ts = square
    free, gated = make_tracker(), make_tracker(min_peak_logit=1e9)
    for tracker in (free, gated):
        tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    window = free.window(stream, int(ts[0]), int(ts[1]))
    moved = free.update(window, int(ts[1]))
    held = gated.update(window, int(ts[1]))
    assert moved != held and held == pytest.approx(tuple(boxes[0]))
    assert (gated.num_held, gated.num_skipped, free.num_held) == (1, 0, 0)
    always_held = make_tracker(min_peak_logit=1e9)
    result = always_held.collect(always_held.track(stream, boxes[0], ts))
    assert result.info["held"] == len(ts) - 1 - result.info["skipped"] > 0
    np.testing.assert_allclose(result.boxes, np.repeat(boxes[:1], len(ts), axis=0))


def test_template_update_blends_features_of_the_located_target(square):
    stream, boxes, ts = square
    fixed, updated = make_tracker(), make_tracker(template_update_rate=0.25)
    for tracker in (fixed, updated):
        tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    initial = updated.locator._template.clone()
    window = fixed.window(stream, int(ts[0]), int(ts[1]))
    assert fixed.update(window, int(ts[1])) == updated.update(window, int(ts[1]))  # same search, same box
    assert torch.equal(fixed.locator._template, initial)  # rate 0 keeps the init template
    target = updated.embed_regions(window, updated._center, [target_region_size(*updated._size)],
                                   updated.exemplar_size, int(ts[0]), int(ts[1]))
    new_features = updated.locator.branches.template(target)
    torch.testing.assert_close(updated.locator._template, 0.75 * initial + 0.25 * new_features)
    with pytest.raises(ConfigError, match="template_update_rate"):
        tracker_preset("fast", template_update_rate=1.5)


def test_an_anchored_template_keeps_its_share_of_the_init_template_over_updates(square):
    stream, boxes, ts = square
    free, anchored = make_tracker(template_update_rate=0.25), make_tracker(template_update_rate=0.25,
                                                                           template_anchor=0.6)
    for tracker in (free, anchored):
        tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    initial = anchored.locator._template.clone()
    window = anchored.window(stream, int(ts[0]), int(ts[1]))
    assert anchored.update(window, int(ts[1])) == free.update(window, int(ts[1]))  # same template, same search
    torch.testing.assert_close(anchored.locator._blended_template, free.locator._template)
    torch.testing.assert_close(anchored.locator._template, 0.6 * initial + 0.4 * free.locator._template)
    window = anchored.window(stream, int(ts[1]), int(ts[2]))
    anchored.update(window, int(ts[2]))
    assert anchored.num_skipped == 0
    blended = anchored.locator._blended_template
    torch.testing.assert_close(anchored.locator._template, 0.6 * initial + 0.4 * blended)
    assert not torch.allclose(blended, initial)
    with pytest.raises(ConfigError, match="template_anchor"):
        tracker_preset("fast", template_anchor=-0.1)


def test_the_online_correlation_filter_finds_its_sample_moved():
    from siamevent.tracking.online_filter import OnlineCorrelationFilter

    rng = np.random.default_rng(0)
    sample = rng.normal(size=(8, 22, 22)).astype(np.float32)
    online = OnlineCorrelationFilter(rate=0.5)
    with pytest.raises(ValueError, match="no sample"):
        online.response(sample, 17)
    online.update(sample, (10.5, 10.5), (8.0, 8.0))  # feature cell 10.5 is response cell 8
    for shift in ((0, 0), (2, -3), (-4, 1)):
        response = online.response(np.roll(sample, shift, axis=(1, 2)), 17)
        assert response.shape == (17, 17)
        assert np.unravel_index(int(response.argmax()), response.shape) == (8 + shift[0], 8 + shift[1])
    # a second sample at another place: the running average still finds both
    other = rng.normal(size=(8, 22, 22)).astype(np.float32)
    online.update(other, (8.5, 12.5), (8.0, 8.0))
    assert online.samples == 2
    for features, peak in ((sample, (8, 8)), (other, (6, 10))):
        response = online.response(features, 17)
        assert np.unravel_index(int(response.argmax()), response.shape) == peak
    # features without energy (nothing fired) teach nothing and answer zeros, never NaN
    blank = OnlineCorrelationFilter(rate=0.5)
    blank.update(np.zeros((8, 22, 22), np.float32), (10.5, 10.5), (8.0, 8.0))
    assert np.array_equal(blank.response(np.zeros((8, 22, 22), np.float32), 17), np.zeros((17, 17)))
    assert np.isfinite(blank.response(sample, 17)).all()


@pytest.mark.parametrize("side", [21, 22])
def test_the_online_filter_is_the_running_ridge_regression_of_its_formula(side):
    """The real-spectrum filter against the module docstring's formula on whole complex spectra."""
    from siamevent.tracking.online_filter import REGULARISATION, OnlineCorrelationFilter

    rng = np.random.default_rng(side)
    hann = np.outer(np.hanning(side + 2)[1:-1], np.hanning(side + 2)[1:-1])

    def spectrum(features):
        windowed = features * hann
        return np.fft.fft2(windowed / (np.sqrt(np.mean(windowed ** 2)) + 1e-8))

    online, rate = OnlineCorrelationFilter(rate=0.3), 0.3
    grid = np.arange(side)
    numerator = denominator = None
    for _ in range(3):
        features = rng.normal(size=(5, side, side))
        position, cells = rng.uniform(4, side - 4, 2), rng.uniform(3, 9, 2)
        online.update(features, position, cells)
        sigma = max(0.1 * np.sqrt(cells[0] * cells[1]), 0.5)
        rows = (grid - position[0] + side / 2) % side - side / 2
        cols = (grid - position[1] + side / 2) % side - side / 2
        label = np.exp(-0.5 * (rows[:, None] ** 2 + cols[None, :] ** 2) / sigma ** 2)
        x = spectrum(features)
        a, b = np.fft.fft2(label)[None] * np.conj(x), np.sum(np.abs(x) ** 2, axis=0)
        numerator = a if numerator is None else (1 - rate) * numerator + rate * a
        denominator = b if denominator is None else (1 - rate) * denominator + rate * b
    new = rng.normal(size=(5, side, side))
    full = np.real(np.fft.ifft2(np.sum(numerator * spectrum(new), axis=0)
                                / (denominator + REGULARISATION * denominator.mean())))
    offset = (side - 15) / 2
    low = int(offset)
    expected = full[low:low + 15, low:low + 15] if offset == low else 0.25 * (
        full[low:low + 15, low:low + 15] + full[low + 1:low + 16, low:low + 15]
        + full[low:low + 15, low + 1:low + 16] + full[low + 1:low + 16, low + 1:low + 16])
    np.testing.assert_allclose(online.response(new, 15), expected, rtol=1e-4, atol=1e-5 * np.abs(expected).max())


class _FixedBranches:
    """Branches whose responses and search features are set by the test, one update at a time."""

    has_scale_head = False

    def __init__(self):
        self.response = self.features = None

    def template(self, z):
        return z

    def responses(self, template, x):
        return self.response[None]

    def responses_scales_and_features(self, template, x, with_scales):
        return self.response[None], None, self.features[None]


def test_the_online_filter_learns_from_located_updates_and_moves_the_target_after_its_warm_up():
    from siamevent.tracking.siamese_core import ONLINE_FILTER_WARMUP

    branches = _FixedBranches()
    locator = SiameseLocator(branches, tracker_preset("fast", window_influence=0.0, scale_head_lr=0.0,
                                                      online_filter_weight=1.0), 127, 255)
    locator.set_template(np.zeros((1, 127, 127), np.float32))
    search = np.zeros((1, 1, 255, 255), np.float32)
    rng = np.random.default_rng(1)
    target = rng.normal(size=(4, 22, 22)).astype(np.float32)
    centred = np.zeros((17, 17), np.float32)
    centred[8, 8] = 1.0
    branches.features = target
    for _ in range(ONLINE_FILTER_WARMUP):  # the Siamese response alone places the target at the centre
        branches.response = centred
        location = locator.locate(search, (100.0, 100.0), (20.0, 20.0), (255.0, 255.0))
        assert location.center == pytest.approx((100.0, 100.0), abs=0.5)
    assert locator.online_filter.samples == ONLINE_FILTER_WARMUP
    # now the Siamese peak is on a distractor; the features show the target 2 cells down, 3 left
    distractor = np.zeros((17, 17), np.float32)
    distractor[2, 14] = 1.0
    branches.response, branches.features = distractor, np.roll(target, (2, -3), axis=(1, 2))
    location = locator.locate(search, (100.0, 100.0), (20.0, 20.0), (255.0, 255.0))
    stride = (255 - 127) / 16  # 8 instance pixels (here sensor pixels) per response cell
    assert location.center == pytest.approx((100.0 - 3 * stride, 100.0 + 2 * stride), abs=1.0)
    # without the filter the same update goes to the distractor
    plain = SiameseLocator(branches, tracker_preset("fast", window_influence=0.0, scale_head_lr=0.0), 127, 255)
    plain.set_template(np.zeros((1, 127, 127), np.float32))
    assert plain.locate(search, (100.0, 100.0), (20.0, 20.0), (255.0, 255.0)).center == pytest.approx(
        (100.0 + 6 * stride, 100.0 - 6 * stride), abs=1.0)
    with pytest.raises(ConfigError, match="online_filter_weight"):
        tracker_preset("fast", online_filter_weight=1.5)
    with pytest.raises(ConfigError, match="online_filter_rate"):
        tracker_preset("fast", online_filter_rate=0.0)


# ------------------------------------------------------------------ tracking and robustness
def test_track_yields_one_finite_box_per_timestamp(square):
    stream, boxes, ts = square
    rows = list(make_tracker().track(stream, boxes[0], ts))
    assert [r[0] for r in rows] == list(ts)
    assert rows[0][1] == tuple(boxes[0])
    out = np.array([r[1] for r in rows])
    assert np.all(np.isfinite(out))
    assert all(r[2] >= 0 for r in rows)


def test_place_moves_the_target_and_keeps_the_template(square):
    """One-step evaluation (experiments/one_step.py): an update from a placed box equals the same
    update of a tracker that arrived at that box by tracking."""
    stream, boxes, ts = square
    tracked = make_tracker()
    rows = list(tracked.track(stream, boxes[0], ts[:3]))
    placed = make_tracker()
    with pytest.raises(TrackingError, match="place\\(\\) before init"):
        placed.place(boxes[1], int(ts[1]))
    placed.init(placed.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    placed.place(rows[1][1], int(ts[1]))
    assert placed.box == pytest.approx(rows[1][1])
    assert placed.update(placed.window(stream, int(ts[1]), int(ts[2])), int(ts[2])) == pytest.approx(rows[2][1])
    placed.place((-50.0, 10.0, 20.0, 20.0), int(ts[2]))  # clamped as init clamps: the centre stays on the sensor
    assert placed.box[0] + placed.box[2] / 2 == 0.0


def test_empty_window_keeps_the_box(square):
    stream, boxes, ts = square
    for edge_detector in (True, False):
        tracker = make_tracker(edge_detector=edge_detector)
        counter = ForwardCounter(tracker)
        tracker.init(tracker.init_events(stream, 0), boxes[0], 0)
        assert tracker.update(EventStream.empty(WIDTH, HEIGHT), 5_000) == tuple(boxes[0])
        assert counter.calls == 1


def test_events_outside_the_region(square):
    _, boxes, _ = square
    far = EventStream.from_arrays(np.full(500, 120), np.full(500, 90), np.arange(1, 501) * 10,
                                  np.ones(500), WIDTH, HEIGHT)
    for edge_detector in (True, False):
        tracker = make_tracker(edge_detector=edge_detector)
        tracker.init(EventStream.empty(WIDTH, HEIGHT), boxes[0], 0)
        box = tracker.update(far, 6_000)
        assert np.all(np.isfinite(box)) and box[2] > 0 and box[3] > 0
        if edge_detector:
            assert box == tuple(boxes[0])


@pytest.mark.parametrize("box", [(-10.0, -8.0, 30.0, 24.0), (500.0, 400.0, 20.0, 20.0), (120.0, 50.0, 40.0, 20.0)])
def test_box_partly_or_wholly_outside_the_sensor(square, box):
    stream, _, ts = square
    rows = list(make_tracker(edge_detector=False).track(stream, box, ts[:3]))
    for _, (x, y, w, h), _ in rows:
        assert 0 <= x + w / 2 <= WIDTH and 0 <= y + h / 2 <= HEIGHT
        assert 0 < w <= WIDTH and 0 < h <= HEIGHT


@pytest.mark.parametrize("box", [(50.0, 40.0, 2.0, 2.0), (0.0, 0.0, float(WIDTH), float(HEIGHT))])
def test_tiny_and_sensor_sized_boxes(square, box):
    stream, _, ts = square
    rows = list(make_tracker(edge_detector=False).track(stream, box, ts[:3]))
    sizes = np.array([r[1][2:] for r in rows])
    assert np.all(np.isfinite(sizes)) and np.all(sizes >= 2.0)
    assert np.all(sizes[:, 0] <= WIDTH) and np.all(sizes[:, 1] <= HEIGHT)


def test_timestamps_beyond_the_stream_keep_the_last_box(square):
    stream, boxes, ts = square
    # The first late window still holds the stream's remaining events; the next two are empty.
    later = np.concatenate([ts[:3], ts[-1] + np.array([1, 2, 3]) * 1_000_000])
    rows = list(make_tracker().track(stream, boxes[0], later))
    assert len(rows) == 6
    assert rows[-1][1] == rows[-2][1] == rows[-3][1]


def test_non_increasing_timestamps_raise(square):
    stream, boxes, ts = square
    with pytest.raises(TrackingError, match="increase strictly"):
        list(make_tracker().track(stream, boxes[0], [0, 20_000, 20_000]))
    tracker = make_tracker()
    tracker.init(stream, boxes[0], 20_000)
    with pytest.raises(TrackingError, match="does not follow"):
        tracker.update(stream, 10_000)
    with pytest.raises(TrackingError, match="init"):
        make_tracker().update(stream, 10_000)


def square_sequence(path, stream, boxes, ts):
    """A sequence folder of ``moving_square``'s events, with a frame per GT row showing the square."""
    import cv2

    from siamevent.data.sequence import Sequence

    def write_frames(folder):
        (folder / "frames").mkdir()
        for k, (x, y, w, h) in enumerate(boxes):
            image = np.full((HEIGHT, WIDTH, 3), 40, np.uint8)
            image[int(y):int(y + h), int(x):int(x + w)] = 220
            cv2.imwrite(str(folder / "frames" / f"{k:06d}.png"), image)

    return Sequence.create(path, stream, boxes, ts, {"source": "test"}, extra_writer=write_frames)


def test_track_sequence_uses_edge_initialisation(tmp_path, square):
    stream, boxes, ts = square
    sequence = square_sequence(tmp_path / "seq", stream, boxes, ts)
    tracker = make_tracker()
    events, window = tracker.edge_init_template(sequence, boxes[0], int(ts[0]))
    assert window == (int(ts[0]) - tracker.config.template_window_us, int(ts[0]))
    assert count_region_events(events, 50, 40, 40, 40) > 50  # the square's outline fired
    result = tracker.track_sequence(sequence)
    assert result.info["template"] == "edge_init"
    assert result.boxes.shape == (len(ts), 4) and np.array_equal(result.timestamps_us, ts)
    assert make_tracker(edge_init=False).track_sequence(sequence).info["template"] == "events"

    # the streaming evaluation starts the tracker the same way as the offline run
    from siamevent.evaluation.streaming import StreamingOptions, stream_track

    streamed = make_tracker()
    templates = []
    original = streamed.edge_init_template

    def recorded(*args):
        templates.append(original(*args))
        return templates[-1]

    streamed.edge_init_template = recorded
    stream_track(streamed, sequence, StreamingOptions())
    assert len(templates) == 1 and templates[0][0] is not None

    # a floor under the sweep (edge_init_min_shift_px) reaches the tracker's template
    floored, _ = make_tracker(edge_init_min_shift_px=3.0).edge_init_template(sequence, boxes[0], int(ts[0]))
    assert len(floored) > len(events)


def test_frames_network_is_refused():
    net = SiamEventNet(ModelConfig(representation="frames", exemplar_size=87, instance_size=127, width_mult=0.25))
    with pytest.raises(TrackingError, match="frames"):
        SiamEventTracker(net, net.config)


def test_missing_shipped_weights_name_the_path(tmp_path, monkeypatch):
    monkeypatch.setattr(pretrained, "WEIGHTS_DIR", tmp_path)
    with pytest.raises(CheckpointError, match=r"fast[/\\]model\.pt.*--weights"):
        SiamEventTracker.from_pretrained("fast")


def test_from_pretrained_loads_a_checkpoint(tmp_path, square):
    from siamevent.training.checkpoint import save_checkpoint
    from siamevent.training.config import ExperimentConfig

    torch.manual_seed(0)
    net = SiamEventNet(SMALL_MODEL)
    path = save_checkpoint(tmp_path / "model.pt", net, ExperimentConfig(name="test", model=SMALL_MODEL))
    tracker = SiamEventTracker.from_pretrained("paper", weights=path, window_mode="duration")
    assert tracker.config.window_mode == "duration" and tracker.config.num_scales == 3
    stream, boxes, ts = square
    reference = list(make_tracker(window_mode="duration").track(stream, boxes[0], ts))
    assert [r[1] for r in tracker.track(stream, boxes[0], ts)] == [r[1] for r in reference]


def test_an_ensemble_averages_its_members_responses(tmp_path, square):
    from siamevent.tracking.ensemble import EnsembleBranches
    from siamevent.training.checkpoint import save_checkpoint
    from siamevent.training.config import ExperimentConfig

    paths = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        paths.append(save_checkpoint(tmp_path / f"m{seed}.pt", SiamEventNet(SMALL_MODEL),
                                     ExperimentConfig(name="test", model=SMALL_MODEL)))
    ensemble = SiamEventTracker.from_pretrained("paper", weights=paths)
    members = [SiamEventTracker.from_pretrained("paper", weights=p) for p in paths]
    stream, boxes, ts = square
    for tracker in (ensemble, *members):
        tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    window = ensemble.window(stream, int(ts[0]), int(ts[1]))
    search_size = search_region_size(*ensemble._size, ensemble.exemplar_size, ensemble.instance_size)
    crops = ensemble.search_tensors(window, search_size, int(ts[0]), int(ts[1]))
    expected = np.mean([m.locator.responses(crops) for m in members], axis=0)
    np.testing.assert_allclose(ensemble.locator.responses(crops), expected, rtol=1e-5, atol=1e-6)
    assert np.isfinite(np.array([r[1] for r in ensemble.track(stream, boxes[0], ts)])).all()
    # the online filter (on in the fast preset) learns on the members' features side by side
    filtered = SiamEventTracker.from_pretrained("paper", weights=paths, online_filter_weight=0.5)
    assert np.isfinite(np.array([r[1] for r in filtered.track(stream, boxes[0], ts)])).all()
    assert filtered.locator.online_filter.samples >= 3
    _, scales, features = filtered.locator.branches.responses_scales_and_features(
        filtered.locator._template, crops, True)
    single = members[0].locator.branches.responses_scales_and_features(members[0].locator._template, crops, False)[2]
    assert scales is None and features.shape == (single.shape[0], 2 * single.shape[1], *single.shape[2:])
    # the template update (on in the fast preset) blends each member's template, anchored or not
    for anchor in (0.0, 0.5):
        updating = SiamEventTracker.from_pretrained("paper", weights=paths, template_update_rate=0.5,
                                                    template_anchor=anchor)
        assert np.isfinite(np.array([r[1] for r in updating.track(stream, boxes[0], ts)])).all()
        first = updating.locator._first_template
        assert [t.shape for t in updating.locator._template] == [t.shape for t in first]
        assert not all(torch.equal(a, b) for a, b in zip(updating.locator._template, first))

    other = ModelConfig(representation="count1", exemplar_size=87, instance_size=127, width_mult=0.25)
    with pytest.raises(TrackingError, match="differs from member 0 in representation"):
        EnsembleBranches([SiamEventNet(SMALL_MODEL), SiamEventNet(other)], [SMALL_MODEL, other])


def test_an_ensemble_of_networks_with_scale_heads_averages_their_scale_maps_too():
    """Without the heads' maps, an ensemble in the one-scale fast preset could never change the box size."""
    from siamevent.tracking.ensemble import EnsembleBranches
    from siamevent.tracking.siamese_core import TorchBranches

    headed = dataclasses.replace(SMALL_MODEL, scale_head=True)
    nets = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        nets.append(SiamEventNet(headed))
    rng = np.random.default_rng(0)
    z = rng.random((1, 2, 87, 87), dtype=np.float32)
    x = rng.random((3, 2, 127, 127), dtype=np.float32)
    ensemble = EnsembleBranches(nets, [headed, headed])
    responses, scales = ensemble.responses_and_scales(ensemble.template(z), x)
    singles = [TorchBranches(net) for net in nets]
    runs = [single.responses_and_scales(single.template(z), x) for single in singles]
    assert scales.shape == runs[0][1].shape
    np.testing.assert_allclose(scales, np.mean([run[1] for run in runs], axis=0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(responses, np.mean([run[0] for run in runs], axis=0), rtol=1e-5, atol=1e-6)
    _, filter_scales, _ = ensemble.responses_scales_and_features(ensemble.template(z), x, True)
    np.testing.assert_allclose(filter_scales, scales, rtol=1e-6)
    assert SiameseLocator(ensemble, tracker_preset("fast"), 87, 127).uses_scale_head

    mixed = EnsembleBranches([nets[0], SiamEventNet(SMALL_MODEL)], [headed, SMALL_MODEL])
    assert mixed.responses_and_scales(mixed.template(z), x)[1] is None
    assert not SiameseLocator(mixed, tracker_preset("fast"), 87, 127).uses_scale_head


def test_a_stream_tracked_from_its_first_event_takes_its_template_from_the_first_window():
    """An event file or live stream initialised at its first event has nothing before the init time:
    the template waits for the first window that shows the target, and the box stays put until then."""
    stream, boxes, stamps = moving_square(num_steps=8)
    late = EventStream(stream.events[stream.events["t"] > 0], stream.width, stream.height)  # nothing at or before t=0
    tracker = make_tracker()
    rows = list(tracker.track(late, boxes[0], stamps))
    assert tracker.deferred_template == "first_window" and tracker.locator.has_template
    assert rows[1][1] == rows[0][1]  # the first update built the template and kept the box
    result = tracker.collect(iter(rows), template="events")
    assert result.info["template"] == "first_window"
    # with events before the init time the template is built at init, as before
    tracker = make_tracker()
    list(tracker.track(stream, boxes[0], stamps))
    assert tracker.deferred_template is None
    # a stream that never shows the target keeps the init box, and says it had no template
    empty_region = EventStream(late.events[late.events["x"] > 120], late.width, late.height)
    tracker = make_tracker()
    rows = list(tracker.track(empty_region, boxes[0], stamps))
    assert all(box == rows[0][1] for _, box, _ in rows)
    assert tracker.collect(iter(rows)).info["template"] == "none"


@pytest.mark.parametrize("seed", range(5))
def test_the_backward_scans_give_the_whole_window_rules_exactly(seed):
    """The edge detector and the density cap scan from the window's end and stop early; their
    answers equal those of a mask over the whole window (count <= T; the cap's latest events)."""
    from siamevent.geometry import target_region_size
    from siamevent.tracking.edge_detector import EdgeDetector, count_region_events, edge_threshold, region_mask

    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 3000))
    stream = EventStream.from_arrays(rng.integers(0, WIDTH, n), rng.integers(0, HEIGHT, n),
                                     np.sort(rng.integers(0, 50_000, n)), rng.integers(0, 2, n), WIDTH, HEIGHT)
    for _ in range(20):
        center = (float(rng.uniform(-10, WIDTH + 10)), float(rng.uniform(-10, HEIGHT + 10)))
        size = (float(rng.uniform(2, 40)), float(rng.uniform(2, 40)))
        ratio = float(rng.choice([0.0, 0.05, 0.5]))
        rw, rh = target_region_size(*size)
        expected = count_region_events(stream, *center, rw, rh) <= edge_threshold(*size, ratio)
        assert EdgeDetector(ratio).is_static(stream, center, size) == expected
        tracker = make_tracker(max_search_density=float(rng.choice([0.01, 0.15, 2.0])))
        tracker._center, tracker._size = center, size
        search = (float(rng.uniform(5, 90)), float(rng.uniform(5, 90)))
        scale = max(tracker.locator.scales)  # the cap applies to the largest scale's region
        largest = (search[0] * scale, search[1] * scale)
        # the whole-window rule: keep the latest max(int(cap x area), 1) inside events
        inside = np.flatnonzero(region_mask(stream, *center, *largest))
        limit = max(int(tracker.config.max_search_density * largest[0] * largest[1]), 1)
        cut = 0 if len(inside) <= limit else int(inside[len(inside) - limit])
        kept, _ = tracker.cap_search_density(stream, search, 0)
        assert len(kept) == len(stream) - cut


def test_loading_the_shipped_tracker_imports_nothing_from_training():
    """Layers import downward only: the tracker reads a checkpoint's network through the model layer."""
    import subprocess
    import sys

    code = ("import sys\nfrom siamevent.tracking.siamevent_tracker import SiamEventTracker\n"
            "tracker = SiamEventTracker.from_pretrained('fast')\n"
            "from siamevent.baselines.siamfc_frames import load_frames_model\nload_frames_model()\n"
            "print(sorted(m for m in sys.modules if m.startswith('siamevent.training')))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_a_region_floor_in_pixels_widens_only_small_targets_regions(square):
    stream, boxes, ts = square
    plain, floored = make_tracker(), make_tracker(min_region_px=60.0)
    for tracker in (plain, floored):
        tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    # a 20 px square's region is 40 px: the 60 px floor widens it (and the search) by 1.5 at the same aspect
    assert floored._search_region() == pytest.approx(tuple(1.5 * np.asarray(plain._search_region())))
    assert floored._floor_log(20.0, 20.0) == pytest.approx(np.log(1.5))
    assert floored._target_region(40.0, 40.0) == plain._target_region(40.0, 40.0)  # an 80 px region: above it
    with pytest.raises(ConfigError, match="min_region_px"):
        TrackerConfig(min_region_px=-1.0)


def test_the_velocity_prior_centres_the_search_where_the_target_is_heading(square):
    stream, boxes, ts = square
    tracker = make_tracker(velocity_rate=1.0, edge_detector=False)
    tracker.init(tracker.init_events(stream, int(ts[0])), boxes[0], int(ts[0]))
    centres = []
    search = tracker.search_tensors
    tracker.search_tensors = lambda events, size, t0, t1: centres.append(tracker._center) or search(events, size,
                                                                                                   t0, t1)
    tracker.locator.locate = lambda *args, **kwargs: dataclasses.replace(
        SiameseLocator.locate(tracker.locator, *args, **kwargs), center=(53.0, 40.0))
    tracker.update(tracker.window(stream, int(ts[0]), int(ts[1])), int(ts[1]))
    tracker.update(tracker.window(stream, int(ts[1]), int(ts[2])), int(ts[2]))
    # the first search is centred on the init box; it found the target 3 px right: at rate 1 the
    # velocity is 3 px per 20 ms, so the second search is centred 3 px right of the located box
    assert centres[0] == pytest.approx((50.0, 40.0))
    assert centres[1] == pytest.approx((56.0, 40.0))
    assert tracker.box[:2] == pytest.approx((53.0 - 10.0, 30.0))  # the reported box is where it was found
    with pytest.raises(ConfigError, match="velocity_rate"):
        TrackerConfig(velocity_rate=1.5)


def test_a_template_reach_takes_earlier_events_only_while_the_template_window_is_under_the_cap():
    stream, boxes, ts = moving_square(step_us=100_000)
    t_init = int(ts[3])
    sparse = EventStream(stream.events[~((stream.t > t_init - 20_000) & (stream.t <= t_init))],
                         WIDTH, HEIGHT)  # nothing in the template window itself
    for events, reach, expect_earlier in ((sparse, 300_000, True), (sparse, 0, False), (stream, 300_000, False)):
        tracker = make_tracker(max_search_density=0.01, template_reach_us=reach)
        window = tracker.init_events(events, t_init)
        assert len(window) == 0 or window.t_first > t_init - max(reach, 20_000)
        tracker._start(tuple(boxes[3]), WIDTH, HEIGHT, t_init)
        kept, t0 = tracker._template_window(window, t_init)
        if expect_earlier:
            assert len(kept) and kept.t_first <= t_init - 20_000 and t0 == int(kept.t_first) - 1
            region = tracker._target_region(*boxes[3][2:])
            # the latest events up to the cap's share of the target region (0.01 per pixel)
            assert count_region_events(kept, boxes[3][0] + 10, boxes[3][1] + 10, *region) == int(0.01 * np.prod(region))
        else:
            assert t0 == t_init - 20_000 and (len(kept) == 0 or kept.t_first > t_init - 20_000)
    with pytest.raises(ConfigError, match="template_reach_us"):
        TrackerConfig(template_reach_us=-1)


def test_an_event_template_share_blends_the_events_before_the_init_into_the_edge_template(tmp_path, square):
    stream, boxes, ts = square
    sequence = square_sequence(tmp_path / "seq", stream, boxes, ts)
    templates = {}
    for share in (0.0, 0.5):
        tracker = make_tracker(event_template_share=share)
        assert tracker.init_sequence(sequence, sequence.events(), boxes[0], int(ts[0])) == "edge_init"
        templates[share] = tracker.locator._template.numpy().copy()
    # the edge template stays the first template (the anchor and re-detection use it)
    np.testing.assert_array_equal(tracker.locator._first_template.numpy(), templates[0.0])
    events, t0 = tracker._template_window(tracker.init_events(stream, int(ts[0])), int(ts[0]))
    assert count_region_events(events, 50, 40, 40, 40) > 0
    event_features = tracker.locator._template_features(tracker.embed_regions(
        events, tracker._center, [tracker._target_region(*tracker._size)], tracker.exemplar_size, t0, int(ts[0])))
    np.testing.assert_allclose(templates[0.5], 0.5 * templates[0.0] + 0.5 * event_features.numpy(),
                               rtol=1e-5, atol=1e-6)
    assert not np.allclose(templates[0.5], templates[0.0])
    # a sequence whose events start at its first frame: the first update's window is blended in instead
    later = EventStream(stream.events[stream.t > int(ts[0])], WIDTH, HEIGHT)
    tracker = make_tracker(event_template_share=0.5)
    tracker.init_sequence(sequence, later, boxes[0], int(ts[0]))
    np.testing.assert_array_equal(tracker.locator._template.numpy(), templates[0.0])
    window = tracker.window(later, int(ts[0]), int(ts[1]))
    first_window = tracker.locator._template_features(tracker.embed_regions(
        window, tracker._center, [tracker._target_region(*tracker._size)], tracker.exemplar_size,
        int(ts[0]), int(ts[1]))).numpy()
    tracker.update(window, int(ts[1]))
    blended = 0.5 * templates[0.0] + 0.5 * first_window
    np.testing.assert_allclose(tracker.locator._template.numpy(), blended, rtol=1e-5, atol=1e-6)
    tracker.update(tracker.window(later, int(ts[1]), int(ts[2])), int(ts[2]))
    np.testing.assert_allclose(tracker.locator._template.numpy(), blended, rtol=1e-5, atol=1e-6)  # once only
    with pytest.raises(ConfigError, match="event_template_share"):
        TrackerConfig(event_template_share=2.0)
