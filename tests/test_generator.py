"""The procedural scene generator: determinism, exact GT, event content, sequence round trip."""

from __future__ import annotations

import numpy as np
import pytest

from siamevent.scenes.generator import SceneConfig, generate_dataset, generate_scene
from siamevent.data.sequence import Dataset, Sequence
from siamevent.errors import ConfigError

# Short scenes at a reduced render rate keep each test to a fraction of a second.
BASE = SceneConfig(duration_us=200_000, render_fps=500.0, gt_rate_hz=50.0, blur_ns=(4, 8))
QUIET = BASE.replace(
    num_distractors_range=(0, 0),
    camera_motion_prob=0.0,
    occlusion_prob=0.0,
    brightness_change_prob=0.0,
    stop_prob=0.0,
)


def mask_box(mask: np.ndarray) -> np.ndarray:
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    return np.array([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1], np.float64)


def corners(box: np.ndarray) -> np.ndarray:
    return np.array([box[0], box[1], box[0] + box[2], box[1] + box[3]])


def events_in_box(scene, t0: int, t1: int, box, margin: float = 0.0) -> int:
    window = scene.events.slice_time_right_closed(t0, t1)
    x0, y0, x1, y1 = corners(np.asarray(box))
    inside = ((window.x >= x0 - margin) & (window.x < x1 + margin)
              & (window.y >= y0 - margin) & (window.y < y1 + margin))
    return int(inside.sum())


def test_same_seed_gives_identical_scene_and_different_seed_differs():
    first = generate_scene(BASE, seed=7)
    again = generate_scene(BASE, seed=7)
    other = generate_scene(BASE, seed=8)
    assert len(first.events) > 0
    np.testing.assert_array_equal(first.events.events, again.events.events)
    np.testing.assert_array_equal(first.boxes, again.boxes)
    np.testing.assert_array_equal(first.frames[3], again.frames[3])
    assert first.meta == again.meta
    assert not np.array_equal(first.boxes, other.boxes)
    assert len(first.events) != len(other.events) or not np.array_equal(
        first.events.events, other.events.events
    )


def test_output_shapes_and_time_axis():
    scene = generate_scene(BASE, seed=1)
    num_rows = 11  # 0 .. 200 ms at 50 Hz, both ends included
    np.testing.assert_array_equal(scene.timestamps_us, np.arange(num_rows) * 20_000)
    assert scene.boxes.shape == (num_rows, 4)
    assert scene.masks.shape == (num_rows, BASE.height, BASE.width)
    assert len(scene.frames) == num_rows and scene.frames[0].shape == (BASE.height, BASE.width, 3)
    assert scene.frames[0].dtype == np.uint8
    assert sorted(scene.blurred) == [4, 8] and all(len(v) == num_rows for v in scene.blurred.values())
    np.testing.assert_array_equal(scene.first_frame, scene.frames[0])
    assert scene.events.t_first > 0 and scene.events.t_last <= scene.timestamps_us[-1]
    assert np.all(np.diff(scene.events.t) >= 0)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_gt_box_matches_bounding_box_of_target_mask(seed):
    config = BASE.replace(occlusion_prob=0.0, camera_motion_prob=0.5)
    scene = generate_scene(config, seed)
    for row in range(0, len(scene.boxes), 2):
        box = scene.boxes[row]
        x0, y0, x1, y1 = corners(box)
        inside = x0 >= 0 and y0 >= 0 and x1 <= config.width and y1 <= config.height
        assert inside, f"target left the view at row {row} though target_exit_fraction is 0"
        np.testing.assert_allclose(corners(box), mask_box(scene.masks[row]), atol=1.0)


def test_partly_out_of_view_box_is_the_in_view_mask_box():
    config = QUIET.replace(duration_us=500_000, target_exit_fraction=0.6,
                           speed_range_px_s=(300.0, 400.0), target_size_range=(50.0, 60.0))
    clipped = 0
    for seed in range(4):
        scene = generate_scene(config, seed)
        out_rows = set(scene.meta["out_of_view_gt_rows"])
        assert 0 not in out_rows, "the init box (row 0) must show the whole target"
        assert ("partially_out_of_view" in scene.meta["attributes"]) == bool(out_rows)
        for row, (box, mask) in enumerate(zip(scene.boxes, scene.masks)):
            if not mask.any():
                assert row in out_rows and np.all(np.isnan(box))
            elif row in out_rows:
                clipped += 1
                np.testing.assert_array_equal(corners(box), mask_box(mask))
            else:
                assert box[0] >= 0 and box[1] >= 0
                assert box[0] + box[2] <= config.width and box[1] + box[3] <= config.height
                np.testing.assert_allclose(corners(box), mask_box(mask), atol=1.0)
    assert clipped > 0, "no scene left the view; the test no longer exercises the clipping path"


def test_moving_target_produces_events_on_the_target():
    scene = generate_scene(QUIET.replace(speed_range_px_s=(80.0, 120.0)), seed=4)
    assert scene.meta["motion"] == "object" and scene.meta["stops_us"] == []
    for row in range(1, len(scene.boxes)):
        t0, t1 = scene.timestamps_us[row - 1], scene.timestamps_us[row]
        on_target = events_in_box(scene, t0, t1, scene.boxes[row], margin=3)
        assert on_target > 20, f"only {on_target} events on the moving target in ({t0}, {t1}] us"


def test_stop_period_with_static_camera_produces_no_target_events():
    config = QUIET.replace(duration_us=600_000, stop_prob=1.0, speed_range_px_s=(80.0, 120.0))
    scene = generate_scene(config, seed=5)
    assert scene.meta["motion"] == "object"
    start, end = scene.meta["stops_us"][0]
    # Whole render frames inside the stop: the simulator stamps a frame interval's
    # events anywhere in it, so the intervals that straddle start or end may fire.
    frame_us = int(1e6 / config.render_fps)
    t0 = -(-start // frame_us) * frame_us
    t1 = end // frame_us * frame_us
    assert t1 - t0 > 50_000
    row = int(np.searchsorted(scene.timestamps_us, start))
    box = scene.boxes[row]
    during = events_in_box(scene, t0, t1, box, margin=3)
    assert during == 0, f"{during} events on the stopped target in ({t0}, {t1}] us"
    assert len(scene.events.slice_time_right_closed(t0, t1)) == 0
    moving = events_in_box(scene, 0, scene.timestamps_us[2], scene.boxes[1], margin=3)
    assert moving > 50


def test_brightness_change_produces_events_over_the_whole_frame():
    config = QUIET.replace(duration_us=600_000, brightness_change_prob=1.0,
                           speed_range_px_s=(20.0, 30.0))
    for seed in (0, 1):
        scene = generate_scene(config, seed)
        ramp = scene.meta["brightness"]["ramp_up_us"]
        fired = np.zeros((config.height, config.width), bool)
        window = scene.events.slice_time_right_closed(*ramp)
        fired[window.y, window.x] = True
        assert fired.mean() > 0.5, (
            f"{scene.meta['brightness']['kind']}-exposure ramp fired only {fired.mean():.0%} of pixels"
        )
        before = scene.events.slice_time_right_closed(0, min(ramp[0], 60_000))
        fired_before = np.zeros_like(fired)
        fired_before[before.y, before.x] = True
        assert fired_before.mean() < 0.25


def test_occluder_hides_the_target_but_the_box_keeps_full_size():
    config = QUIET.replace(duration_us=600_000, occlusion_prob=1.0, target_scale_change=0.0)
    scene = generate_scene(config, seed=2)
    assert "occlusion" in scene.meta["attributes"]
    assert scene.visible_fraction.min() < 0.7
    assert scene.meta["occluded_gt_rows"]
    sizes = scene.boxes[:, 2:]
    np.testing.assert_allclose(sizes, sizes[0][None, :].repeat(len(sizes), axis=0))


def test_camera_motion_moves_the_static_scene_with_the_target():
    scene = generate_scene(QUIET.replace(camera_motion_prob=1.0, both_motion_prob=0.0), seed=3)
    assert scene.meta["motion"] == "camera"
    # The whole view shifts: the background fires far from the target too.
    fired = np.zeros((BASE.height, BASE.width), bool)
    fired[scene.events.y, scene.events.x] = True
    x0, y0, x1, y1 = corners(scene.boxes[0]).astype(int)
    away = fired.copy()
    away[max(y0 - 20, 0):y1 + 20, max(x0 - 20, 0):x1 + 20] = False
    assert away.mean() > 0.05
    assert np.abs(np.diff(scene.boxes[:, :2], axis=0)).sum() > 1.0


def test_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="whole multiple"):
        SceneConfig(render_fps=1000.0, gt_rate_hz=300.0)
    with pytest.raises(ConfigError, match="unknown key"):
        SceneConfig.from_dict({"num_distractor": 2})
    with pytest.raises(ConfigError, match="probability"):
        SceneConfig(stop_prob=1.5)
    restored = SceneConfig.from_dict(BASE.to_dict())
    assert restored == BASE


def test_scene_writes_and_reloads_as_sequence(tmp_path):
    scene = generate_scene(BASE.replace(occlusion_prob=1.0), seed=11)
    sequence = scene.to_sequence(tmp_path / "scene")
    reloaded = Sequence(tmp_path / "scene")
    assert isinstance(sequence, Sequence) and reloaded.width == BASE.width
    np.testing.assert_allclose(reloaded.groundtruth, scene.boxes, atol=0.005)
    np.testing.assert_array_equal(reloaded.timestamps_us, scene.timestamps_us)
    np.testing.assert_array_equal(reloaded.events().events, scene.events.events)
    frames = list(reloaded.frame_images())
    np.testing.assert_array_equal(frames[5], scene.frames[5])
    blurred = list(reloaded.frame_images("blur_8"))
    np.testing.assert_array_equal(blurred[5], scene.blurred[8][5])
    assert reloaded.meta["seed"] == 11 and reloaded.meta["source"] == "siamevent.scenes.generator"
    with pytest.raises(Exception, match="overwrite"):
        scene.to_sequence(tmp_path / "scene")


def test_generate_dataset_is_deterministic(tmp_path):
    config = BASE.replace(duration_us=60_000, keep_frames=False, blur_ns=())
    dataset = generate_dataset(tmp_path / "a", 2, config, seed=3, progress=False)
    again = generate_dataset(tmp_path / "b", 2, config, seed=3, progress=False)
    assert isinstance(dataset, Dataset) and dataset.names == ["scene_0000", "scene_0001"]
    for first, second in zip(dataset, again):
        np.testing.assert_array_equal(first.groundtruth, second.groundtruth)
        np.testing.assert_array_equal(first.events().events, second.events().events)
    assert not np.array_equal(dataset[0].groundtruth, dataset[1].groundtruth)
    assert not dataset[0].has_frames


def test_bundled_photos_load_offline():
    from siamevent.scenes.textures import PHOTO_NAMES, load_photo

    for name in PHOTO_NAMES:
        photo = load_photo(name)
        assert photo.ndim == 3 and photo.shape[2] == 3 and photo.dtype == np.float32, name
        assert photo.max() > photo.min(), name


def test_motion_resumes_along_its_heading_after_a_stop():
    from siamevent.scenes.trajectories import stop_envelope, wandering_path

    times = np.arange(0, 600_000, 1000)
    stop = (200_000, 350_000)
    rng_seed = 9
    free = wandering_path(np.random.default_rng(rng_seed), times, 100.0, (0, 0, 1e6, 1e6), start=(5e5, 5e5))
    stopped = wandering_path(np.random.default_rng(rng_seed), times, 100.0, (0, 0, 1e6, 1e6),
                             stop_envelope(times, [stop]), start=(5e5, 5e5))
    inside = (times >= stop[0]) & (times <= stop[1])
    assert np.ptp(stopped[inside], axis=0).max() == 0.0
    # Once moving again, the stopped path repeats the free path's steps, delayed by the stop.
    step_free = np.diff(free, axis=0)
    step_stopped = np.diff(stopped, axis=0)
    delay = int((stop[1] - stop[0]) / 1000) + 20  # the stop plus its ramp
    later = np.arange(400, 590)
    np.testing.assert_allclose(step_stopped[later], step_free[later - delay], atol=0.02)
