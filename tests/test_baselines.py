"""Baselines on small synthetic inputs, the registry, the streaming clock and the RPG builder."""

import numpy as np
import pytest

from siamevent.errors import SiamEventError
from siamevent.evaluation.metrics import iou
from siamevent.events import EventStream
from siamevent.tracking.base import EventTracker

WIDTH, HEIGHT = 96, 72


def moving_square_events(seed=0, steps=30, step_us=10_000, speed_px=1.0, background=0, background_speed=0.0):
    """Edge events of a 16x16 square moving right by ``speed_px`` per step, plus ``background``
    events per step from 150 fixed texture dots that move by ``background_speed`` (the camera)."""
    rng = np.random.default_rng(seed)
    dots = rng.uniform(0, [WIDTH, HEIGHT], size=(150, 2))
    xs, ys, ts, ps = [], [], [], []
    for k in range(steps + 1):
        x0, y0 = 20 + speed_px * k, 28
        n = 300
        t = k * step_us + np.sort(rng.integers(0, step_us, n))
        side = rng.integers(0, 4, n)
        u = rng.uniform(0, 16, n)
        ex = np.select([side == 0, side == 1, side == 2], [x0 + u, x0 + u, x0], x0 + 16)
        ey = np.select([side == 0, side == 1, side == 2], [y0, y0 + 16, y0 + u], y0 + u)
        xs.append(ex); ys.append(ey); ts.append(t); ps.append(side % 2)
        if background:
            t = k * step_us + rng.integers(0, step_us, background)
            which = rng.integers(0, len(dots), background)
            xs.append((dots[which, 0] + background_speed * t / step_us) % WIDTH)
            ys.append(dots[which, 1])
            ts.append(t)
            ps.append(rng.integers(0, 2, background))
    x, y, t, p = (np.concatenate(a) for a in (xs, ys, ts, ps))
    order = np.argsort(t, kind="stable")
    return EventStream.from_arrays(np.clip(np.rint(x[order]), 0, WIDTH - 1), np.clip(np.rint(y[order]), 0, HEIGHT - 1),
                                   t[order], p[order], WIDTH, HEIGHT)


def test_opencv_factories_exist():
    from siamevent.baselines.opencv_trackers import create_opencv_tracker

    assert create_opencv_tracker("csrt") is not None and create_opencv_tracker("kcf") is not None
    with pytest.raises(SiamEventError, match="unknown OpenCV tracker"):
        create_opencv_tracker("mosse")


def test_render_event_frame_signs_polarity():
    from siamevent.baselines.event_frames import render_event_frame

    stream = EventStream.from_arrays([1, 1, 2], [0, 0, 0], [0, 1, 2], [1, 1, 0], 4, 2)
    image = render_event_frame(stream, max_count=4)
    assert image.shape == (2, 4, 3)
    assert image[0, 1, 0] == 128 + 2 * 31 and image[0, 2, 0] == 128 - 31 and image[1, 0, 0] == 128


@pytest.mark.parametrize("name", ["kcf", "csrt"])
def test_event_frame_tracker_follows_moving_square(name):
    from siamevent.evaluation.registry import make_tracker

    stream = moving_square_events()
    ts = np.arange(1, 31) * 10_000
    tracker = make_tracker(name, accumulation_us=20_000)
    rows = list(tracker.track(stream, (21, 28, 16, 16), ts))
    final = np.array(rows[-1][1])
    assert iou([final], [[20 + 30, 28, 16, 16]])[0] > 0.5


def test_global_motion_fit_recovers_translation():
    from siamevent.baselines.mitrokhin import fit_global_motion

    rng = np.random.default_rng(1)
    x0, y0 = rng.uniform(20, 220, 300), rng.uniform(20, 160, 300)
    idx = rng.integers(0, 300, 3000)
    tau = np.sort(rng.uniform(0, 1, 3000))
    x = np.rint(x0[idx] + 4 * tau) + rng.uniform(-0.5, 0.5, 3000)
    y = np.rint(y0[idx] - 2 * tau) + rng.uniform(-0.5, 0.5, 3000)
    params = fit_global_motion(x, y, tau, 240, 180, np.zeros(4), 200, 1.0, 0.02)
    np.testing.assert_allclose(params[:2], [4, -2], atol=0.3)


def test_mitrokhin_tracks_independently_moving_object_against_camera_motion():
    from siamevent.baselines.mitrokhin import MitrokhinTracker

    stream = moving_square_events(speed_px=1.5, background=900, background_speed=-1.0)
    ts = np.arange(2, 31) * 10_000
    tracker = MitrokhinTracker(ego_motion_fallback=False)
    rows = list(tracker.track(stream, (20 + 1.5 * 2, 28, 16, 16), ts))
    final = np.array(rows[-1][1])
    assert iou([final], [[20 + 1.5 * 30, 28, 16, 16]])[0] > 0.3


def test_registry_names_and_missing_weights_error():
    from siamevent.evaluation.registry import TRACKER_NAMES, make_tracker, parse_tracker_names

    for required in ("siamevent", "siamfc", "siamfc-blur8", "siamfc-blur16", "mitrokhin", "csrt", "kcf", "csrt-frames"):
        assert required in TRACKER_NAMES
    with pytest.raises(SiamEventError, match="unknown tracker"):
        parse_tracker_names("kcf,nope")
    with pytest.raises(SiamEventError, match="model.pt"):
        make_tracker("siamfc", weights="/nonexistent/model.pt")


def test_siamfc_frame_tracker_runs_the_shared_search():
    torch = pytest.importorskip("torch")
    from siamevent.baselines.siamfc_frames import SiamFCFrameTracker
    from siamevent.models.siamese import SiamEventNet
    from siamevent.training.config import ModelConfig

    torch.manual_seed(0)
    net = SiamEventNet(ModelConfig(representation="frames", width_mult=0.25))
    tracker = SiamFCFrameTracker(net=net, config="fast")
    image = np.zeros((120, 160, 3), np.uint8)
    image[40:70, 50:80] = 255
    tracker.init_frame(image, (50, 40, 30, 30))
    box = tracker.update_frame(image)
    assert np.all(np.isfinite(box)) and box[2] > 0 and box[3] > 0
    assert 0 <= box[0] + box[2] / 2 <= 160 and 0 <= box[1] + box[3] / 2 <= 120


class ClockTracker(EventTracker):
    """Reports its update time in x, so the streaming bookkeeping can be checked exactly."""

    name = "clock"

    def init(self, events, box, t_us):
        pass

    def update(self, events, t_us):
        return (t_us / 1000.0, 0.0, 1.0, 1.0)


class FakeSequence:
    def __init__(self, timestamps):
        self.timestamps_us = np.asarray(timestamps, dtype=np.int64)
        self.init_box = np.array([0.0, 0.0, 1.0, 1.0])

    def events(self):
        return EventStream.empty(10, 10)


def test_streaming_reports_last_box_available_before_each_gt_time(monkeypatch):
    from siamevent.evaluation import streaming

    monkeypatch.setattr(streaming, "_elapsed_us", lambda start, factor: int(3000 * factor))
    result = streaming.stream_track(ClockTracker(), FakeSequence([0, 2000, 4000, 6000, 8000, 10000]))
    # init ends at 3000; updates at t=3000 (ready 6000) and t=6000 (ready 9000); t=9000 would be ready at 12000
    assert result.info["num_updates"] == 3
    np.testing.assert_allclose(result.boxes[:, 0], [0, 0, 0, 3, 3, 6])


def test_build_rpg_dataset(shared_data, tmp_path):
    pytest.importorskip("siamevent.events.io")
    from siamevent.data.rpg import build_rpg_dataset

    dataset = build_rpg_dataset(shared_data / "events" / "rpg_dynamic_translation_0.49s", tmp_path / "rpg")
    assert dataset.names == ["books", "cup", "drone", "head", "monitor"]
    head = dataset["head"]
    assert len(head.groundtruth) == 49 and head.timestamps_us[0] == 10_000
    np.testing.assert_allclose(head.init_box, [2, 12, 31, 38])
    assert len(head.events()) == 58_682 and (head.width, head.height) == (240, 180)
