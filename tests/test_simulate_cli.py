"""``siamevent simulate`` and ``simulate_to_sequence``: what lands in the sequence directory."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from siamevent.cli import main
from siamevent.data.inputs import load_video_input
from siamevent.data.sequence import Sequence, read_timestamps_us
from siamevent.data.simulate_sequence import resolve_upsample_fps, simulate_to_sequence
from siamevent.errors import ConfigError, SequenceError
from siamevent.simulator import SimulatorConfig, simulate_frames

WIDTH, HEIGHT = 48, 32
NUM_FRAMES = 5


def _moving_square(index: int) -> np.ndarray:
    image = np.full((HEIGHT, WIDTH, 3), 40, np.uint8)
    image[:, :, 2] = 60  # a reddish background, so colour survives into the blur frames
    x = 6 + 5 * index
    image[10:22, x : x + 10] = (200, 220, 240)
    return image


@pytest.fixture
def otb_folder(tmp_path):
    """A 10 fps OTB folder: a bright square moving 5 px a frame, GT 1-based as OTB writes it."""
    root = tmp_path / "square"
    (root / "img").mkdir(parents=True)
    for k in range(NUM_FRAMES):
        cv2.imwrite(str(root / "img" / f"{k + 1:06d}.jpg"), _moving_square(k))
    gt = [f"{7 + 5 * k},11,10,12" for k in range(NUM_FRAMES - 1)] + ["nan,nan,nan,nan"]
    (root / "groundtruth_rect.txt").write_text("\n".join(gt) + "\n")
    (root / "meta.json").write_text(json.dumps({"fps": 10, "name": "square"}))
    return root


def test_cli_writes_a_complete_sequence(otb_folder, tmp_path, capsys):
    out = tmp_path / "seq"
    assert main(["simulate", str(otb_folder), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}: 5 frames (48x32, 10 fps, upsampled to 240 fps)" in printed
    assert " events, " in printed and printed.rstrip().endswith(" s")

    sequence = Sequence(out)
    assert (sequence.width, sequence.height) == (WIDTH, HEIGHT)
    np.testing.assert_allclose(sequence.groundtruth[:4], [[6 + 5 * k, 10, 10, 12] for k in range(4)])
    assert np.all(np.isnan(sequence.groundtruth[4]))
    np.testing.assert_array_equal(sequence.timestamps_us, [0, 100000, 200000, 300000, 400000])
    np.testing.assert_array_equal(read_timestamps_us(out / "frame_timestamps.txt"), sequence.timestamps_us)

    meta = sequence.meta
    assert meta["upsample_fps"] == 240.0 and meta["fps"] == 10.0
    assert meta["frames_simulated"] == 4 * 24 + 1
    assert meta["simulator"] == SimulatorConfig().to_dict()
    assert meta["blur_ns"] == [8, 16]
    assert meta["source"]["kind"] == "otb" and meta["source"]["input_meta"]["name"] == "square"

    events = sequence.events()
    assert len(events.events) == meta["num_events"] > 0
    assert events.events["t"].min() > 0 and events.events["t"].max() <= 400000
    assert np.all(np.diff(events.events["t"]) >= 0)
    assert set(np.unique(events.events["p"])) == {0, 1}

    frame_paths = sequence.frame_paths("frames")
    originals = sorted((otb_folder / "img").iterdir())
    assert [p.read_bytes() for p in frame_paths] == [p.read_bytes() for p in originals]
    for kind in ("blur_8", "blur_16"):
        blurred = list(sequence.frame_images(kind))
        assert len(blurred) == NUM_FRAMES and blurred[0].shape == (HEIGHT, WIDTH, 3)


def test_blur_frames_average_the_last_n_frames(otb_folder, tmp_path):
    video = load_video_input(otb_folder)
    sequence = simulate_to_sequence(video, tmp_path / "seq", upsample_fps=0, blur_ns=(1, 3), progress=False)
    originals = [f.astype(np.float64) for f in video.iter_frames()]
    sharp = [f.astype(np.float64) for f in sequence.frame_images("blur_1")]
    merged = [f.astype(np.float64) for f in sequence.frame_images("blur_3")]
    for k in range(NUM_FRAMES):
        # the first frames have fewer than 3 frames behind them: the mean of those there are
        expected = np.mean(originals[max(0, k - 2) : k + 1], axis=0)
        assert np.abs(merged[k] - expected).mean() < 2.0, k  # JPEG quality 95
        assert np.abs(sharp[k] - originals[k]).mean() < 2.0, k
    assert np.abs(merged[4] - originals[4]).mean() > 10.0  # the square really is smeared


def test_events_match_the_simulator_without_upsampling(otb_folder, tmp_path):
    video = load_video_input(otb_folder)
    config = SimulatorConfig(threshold_pos=0.2, threshold_neg=0.25)
    sequence = simulate_to_sequence(video, tmp_path / "seq", config=config, upsample_fps=0, progress=False)
    expected = simulate_frames(video.iter_frames(), video.timestamps_us, config=config)
    np.testing.assert_array_equal(sequence.events().events, expected.events)
    assert sequence.meta["upsample_fps"] is None and sequence.meta["frames_simulated"] == NUM_FRAMES


def test_cli_options_reach_the_simulator(otb_folder, tmp_path):
    out = tmp_path / "seq"
    argv = ["simulate", str(otb_folder), "--out", str(out), "--threshold", "0.3", "--seed", "7",
            "--threshold-sigma", "0.02", "--refractory-us", "50", "--noise-rate", "1.5",
            "--upsample-fps", "60", "--no-blur"]
    assert main(argv) == 0
    meta = Sequence(out).meta
    assert meta["simulator"] == SimulatorConfig(
        threshold_pos=0.3, threshold_neg=0.3, threshold_sigma=0.02, refractory_us=50,
        shot_noise_rate_hz=1.5, seed=7,
    ).to_dict()
    assert meta["fps"] == 10.0 and meta["upsample_fps"] == 60.0
    assert meta["frames_simulated"] == 4 * 6 + 1
    assert meta["blur_ns"] == [] and not (out / "blur_8").exists()
    assert Sequence(out).timestamps_us[-1] == 400000


def test_cli_no_upsample(otb_folder, tmp_path):
    assert main(["simulate", str(otb_folder), "--out", str(tmp_path / "seq"), "--no-upsample"]) == 0
    assert Sequence(tmp_path / "seq").meta["frames_simulated"] == NUM_FRAMES


def test_input_without_gt_gets_nan_rows(tmp_path):
    root = tmp_path / "esim"
    (root / "images").mkdir(parents=True)
    for k in range(4):
        cv2.imwrite(str(root / "images" / f"image_{k:05d}.png"), _moving_square(k)[:, :, 0])
    (root / "timestamps.txt").write_text("".join(f"{1.0 + 0.002 * k:.6f}\n" for k in range(4)))
    sequence = simulate_to_sequence(load_video_input(root), tmp_path / "seq", progress=False)
    assert sequence.groundtruth.shape == (4, 4) and np.all(np.isnan(sequence.groundtruth))
    assert sequence.meta["has_groundtruth"] is False
    assert sequence.meta["upsample_fps"] is None  # 500 fps needs no upsampling
    np.testing.assert_array_equal(sequence.timestamps_us, [0, 2000, 4000, 6000])
    # PNG inputs are copied, not re-encoded
    assert [p.read_bytes() for p in sequence.frame_paths()] == [
        p.read_bytes() for p in sorted((root / "images").iterdir())
    ]
    with pytest.raises(SequenceError, match="init box"):
        _ = sequence.init_box


def test_video_file_frames_are_written_as_png(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (WIDTH, HEIGHT))
    for k in range(3):
        writer.write(_moving_square(k))
    writer.release()
    out = tmp_path / "seq"
    assert main(["simulate", str(path), "--out", str(out), "--no-upsample"]) == 0
    sequence = Sequence(out)
    assert [p.suffix for p in sequence.frame_paths()] == [".png"] * 3
    decoded = list(load_video_input(path).iter_frames())
    np.testing.assert_array_equal(next(sequence.frame_images()), decoded[0])


def test_existing_output_needs_overwrite(otb_folder, tmp_path, capsys):
    out = tmp_path / "seq"
    assert main(["simulate", str(otb_folder), "--out", str(out), "--no-upsample", "--no-blur"]) == 0
    capsys.readouterr()
    assert main(["simulate", str(otb_folder), "--out", str(out), "--no-upsample"]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "already exists; pass overwrite=True (CLI: --overwrite)" in error
    assert main(["simulate", str(otb_folder), "--out", str(out), "--no-upsample", "--overwrite"]) == 0
    assert (out / "blur_8").is_dir()


def test_cli_reports_bad_input_in_one_line(otb_folder, tmp_path, capsys):
    (otb_folder / "groundtruth_rect.txt").write_text("1,1,4,4\n")
    assert main(["simulate", str(otb_folder), "--out", str(tmp_path / "seq")]) == 1
    error = capsys.readouterr().err
    assert error.startswith("siamevent simulate: error: ") and "1 GT rows but 5 frames" in error
    assert not (tmp_path / "seq").exists()


def test_failed_run_leaves_nothing_behind(otb_folder, tmp_path):
    video = load_video_input(otb_folder)
    (otb_folder / "img" / "000004.jpg").write_bytes(b"broken after loading")
    with pytest.raises(SequenceError, match=r"000004\.jpg: unreadable image"):
        simulate_to_sequence(video, tmp_path / "seq", progress=False)
    assert list(tmp_path.iterdir()) == [otb_folder]


def test_bad_threshold_is_a_config_error(otb_folder, tmp_path, capsys):
    assert main(["simulate", str(otb_folder), "--out", str(tmp_path / "seq"), "--threshold", "0"]) == 1
    assert "threshold_pos: must be > 0" in capsys.readouterr().err


def test_upsample_fps_rules():
    assert resolve_upsample_fps(10.0, None) == 240.0
    assert resolve_upsample_fps(536.0, None) is None
    assert resolve_upsample_fps(30.0, 0) is None
    assert resolve_upsample_fps(30.0, 120) == 120.0
    with pytest.raises(ConfigError, match="must be above the input's 30 fps"):
        resolve_upsample_fps(30.0, 24.0)


def test_blur_ns_must_be_distinct_and_positive(otb_folder, tmp_path):
    with pytest.raises(ConfigError, match="distinct integer >= 1"):
        simulate_to_sequence(load_video_input(otb_folder), tmp_path / "seq", blur_ns=(8, 8))


def test_shared_video_head(shared_data, tmp_path):
    """The first 4 frames of a real 10 fps UAV123 video, upsampled: boxes and times carried over."""
    video = load_video_input(shared_data / "frames" / "uav123_10fps_wakeboard5")
    head = dataclasses.replace(
        video, timestamps_us=video.timestamps_us[:4], boxes=video.boxes[:4], frame_paths=video.frame_paths[:4]
    )
    sequence = simulate_to_sequence(head, tmp_path / "wakeboard5", progress=False)
    np.testing.assert_allclose(sequence.groundtruth, video.boxes[:4], atol=0.005)
    assert sequence.meta["frames_simulated"] == 3 * 24 + 1
    assert (sequence.width, sequence.height) == (480, 270)
    assert sequence.meta["num_events"] > 10000  # very fast motion: plenty of events
