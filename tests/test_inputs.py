"""Video inputs for ``simulate``: OTB, VOT, image folders with timestamps, video files, and bad input."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from siamevent.data.inputs import DEFAULT_FPS, load_video_input
from siamevent.errors import SequenceError

WIDTH, HEIGHT = 32, 24


def _frame(index: int, width: int = WIDTH, height: int = HEIGHT) -> np.ndarray:
    image = np.zeros((height, width, 3), np.uint8)
    image[:, :, 1] = 20 * index
    image[4:10, 2 + index : 8 + index] = 255
    return image


def _write_images(folder, count, suffix=".jpg", start=1, sizes=None):
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(count):
        width, height = sizes[k] if sizes else (WIDTH, HEIGHT)
        assert cv2.imwrite(str(folder / f"{start + k:06d}{suffix}"), _frame(k, width, height))


def _make_otb(root, count=4, gt_lines=None, meta=None):
    root.mkdir()
    _write_images(root / "img", count)
    if gt_lines is None:
        gt_lines = [f"{3 + k}\t{5}\t{6}\t{7}" for k in range(count)]
    (root / "groundtruth_rect.txt").write_text("\n".join(gt_lines) + "\n")
    if meta is not None:
        (root / "meta.json").write_text(json.dumps(meta))
    return root


def test_otb_folder_boxes_become_zero_based(tmp_path):
    root = _make_otb(tmp_path / "otb", gt_lines=["3\t5\t6\t7", "4,5,6,7", "5 5 6 7", "nan,nan,nan,nan"])
    video = load_video_input(root)
    assert video.kind == "otb"
    assert (video.width, video.height, video.num_frames) == (WIDTH, HEIGHT, 4)
    np.testing.assert_allclose(video.boxes[:3], [[2, 4, 6, 7], [3, 4, 6, 7], [4, 4, 6, 7]])
    assert np.all(np.isnan(video.boxes[3]))
    assert video.fps == DEFAULT_FPS
    assert video.source["fps_source"] == "default"
    assert video.timestamps_us.dtype == np.int64
    np.testing.assert_array_equal(video.timestamps_us, [0, 33333, 66667, 100000])
    assert [p.name for p in video.frame_paths] == [f"{k:06d}.jpg" for k in range(1, 5)]


def test_frames_decode_lazily_as_bgr_uint8(tmp_path):
    video = load_video_input(_make_otb(tmp_path / "otb"))
    frames = list(video.iter_frames())
    assert len(frames) == 4
    assert all(f.shape == (HEIGHT, WIDTH, 3) and f.dtype == np.uint8 for f in frames)
    # the green ramp survives JPEG to within a few levels: the frames come in file order
    assert [int(round(f[20, 20, 1] / 20)) for f in frames] == [0, 1, 2, 3]


def test_fps_from_meta_json_wins_over_argument(tmp_path):
    root = _make_otb(tmp_path / "otb", meta={"fps": 10})
    video = load_video_input(root)
    assert video.fps == 10.0 and video.source["fps_source"] == "meta.json"
    np.testing.assert_array_equal(video.timestamps_us, [0, 100000, 200000, 300000])
    assert video.source["input_meta"] == {"fps": 10}
    with pytest.warns(UserWarning, match="--fps 20 is ignored"):
        kept = load_video_input(root, fps=20)
    assert kept.fps == 10.0 and kept.source["fps_source"] == "meta.json"
    plain = _make_otb(tmp_path / "plain")
    override = load_video_input(plain, fps=20)
    assert override.source["fps_source"] == "argument"
    assert override.timestamps_us[-1] == 150000


def test_vot_polygon_becomes_axis_aligned_box(tmp_path):
    root = tmp_path / "vot"
    _write_images(root / "color", 3)
    (root / "groundtruth.txt").write_text(
        "11,21,31,21,31,41,11,41\n"  # axis-aligned square drawn as a polygon
        "20,10,30,20,20,30,10,20\n"  # a diamond
        "5,6,7,8\n"  # VOT also allows plain x,y,w,h
    )
    video = load_video_input(root)
    assert video.kind == "vot"
    np.testing.assert_allclose(video.boxes, [[10, 20, 20, 20], [9, 9, 20, 20], [4, 5, 7, 8]])


def test_vot_images_at_top_level(tmp_path):
    root = tmp_path / "vot"
    _write_images(root, 2, suffix=".png")
    (root / "groundtruth.txt").write_text("1,1,4,4\n2,2,4,4\n")
    video = load_video_input(root)
    assert video.num_frames == 2 and video.frame_paths[0].parent == root


def test_image_folder_with_seconds_timestamps_has_no_boxes(tmp_path):
    root = tmp_path / "esim"
    _write_images(root / "images", 3, suffix=".png", start=0)
    (root / "timestamps.txt").write_text("10.000000\n10.002500\n10.005000")
    video = load_video_input(root)
    assert video.kind == "image_folder" and video.boxes is None
    np.testing.assert_array_equal(video.timestamps_us, [0, 2500, 5000])
    assert video.fps == pytest.approx(400.0)
    assert video.source["fps_source"] == "timestamps.txt"


def test_fps_argument_is_ignored_beside_timestamps(tmp_path):
    root = tmp_path / "esim"
    _write_images(root / "images", 2, suffix=".png")
    (root / "timestamps.txt").write_text("0.0\n0.01\n")
    with pytest.warns(UserWarning, match="--fps 30 is ignored"):
        video = load_video_input(root, fps=30)
    np.testing.assert_array_equal(video.timestamps_us, [0, 10000])


def test_natural_sort_of_unpadded_names(tmp_path):
    root = tmp_path / "plain"
    root.mkdir()
    for k in (1, 2, 10):
        cv2.imwrite(str(root / f"{k}.png"), _frame(k))
    assert [p.name for p in load_video_input(root).frame_paths] == ["1.png", "2.png", "10.png"]


def test_video_file(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (WIDTH, HEIGHT))
    for k in range(5):
        writer.write(_frame(k))
    writer.release()
    video = load_video_input(path)
    assert video.kind == "video" and video.boxes is None and video.frame_paths is None
    assert (video.width, video.height, video.num_frames, video.fps) == (WIDTH, HEIGHT, 5, 25.0)
    np.testing.assert_array_equal(video.timestamps_us, [0, 40000, 80000, 120000, 160000])
    frames = list(video.iter_frames())
    assert len(frames) == 5 and frames[0].shape == (HEIGHT, WIDTH, 3)
    assert load_video_input(path, fps=50).timestamps_us[1] == 20000


# ----------------------------------------------------------------- bad input
def test_frames_of_different_sizes(tmp_path):
    root = tmp_path / "mixed"
    _write_images(root / "img", 3, sizes=[(WIDTH, HEIGHT), (WIDTH, HEIGHT), (WIDTH + 2, HEIGHT)])
    (root / "groundtruth_rect.txt").write_text("1,1,4,4\n" * 3)
    with pytest.raises(SequenceError, match=r"000003\.jpg: frame is 34x24 but 000001\.jpg is 32x24"):
        load_video_input(root)


def test_gt_row_count_must_match_frames(tmp_path):
    root = _make_otb(tmp_path / "otb", count=4, gt_lines=["1,1,4,4"] * 3)
    with pytest.raises(SequenceError, match=r"groundtruth_rect\.txt: 3 GT rows but 4 frames"):
        load_video_input(root)


def test_gt_with_wrong_number_of_values(tmp_path):
    root = _make_otb(tmp_path / "otb", count=2, gt_lines=["1,1,4,4", "1,1,4"])
    with pytest.raises(SequenceError, match=r"groundtruth_rect\.txt:2: expected 4 values"):
        load_video_input(root)


def test_unreadable_image(tmp_path):
    root = _make_otb(tmp_path / "otb", count=3)
    (root / "img" / "000002.jpg").write_bytes(b"not a jpeg at all")
    with pytest.raises(SequenceError, match=r"000002\.jpg: unreadable image"):
        load_video_input(root)


def test_truncated_image_fails_while_decoding(tmp_path):
    root = tmp_path / "plain"
    _write_images(root, 3, suffix=".png")
    path = root / "000003.png"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # the header survives, the pixel data does not
    video = load_video_input(root)
    with pytest.raises(SequenceError, match=r"000003\.png: unreadable image"):
        list(video.iter_frames())


def test_timestamps_going_backwards(tmp_path):
    root = tmp_path / "esim"
    _write_images(root / "images", 3, suffix=".png")
    (root / "timestamps.txt").write_text("0.0\n0.002\n0.001\n")
    with pytest.raises(SequenceError, match=r"timestamps\.txt: timestamps go backwards or repeat at image 2"):
        load_video_input(root)


def test_timestamp_count_must_match_images(tmp_path):
    root = tmp_path / "esim"
    _write_images(root / "images", 3, suffix=".png")
    (root / "timestamps.txt").write_text("0.0\n0.002\n")
    with pytest.raises(SequenceError, match=r"2 timestamps but 3 images"):
        load_video_input(root)


def test_video_opencv_cannot_open(tmp_path):
    path = tmp_path / "broken.mp4"
    path.write_bytes(b"\x00" * 64)
    with pytest.raises(SequenceError, match=r"broken\.mp4: OpenCV cannot open this video"):
        load_video_input(path)


def test_missing_path(tmp_path):
    with pytest.raises(SequenceError, match=r"nowhere: input not found"):
        load_video_input(tmp_path / "nowhere")


def test_unknown_layout(tmp_path):
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "readme.txt").write_text("no frames here")
    with pytest.raises(SequenceError, match=r"notes: unknown layout"):
        load_video_input(tmp_path / "notes")


def test_unknown_file_type(tmp_path):
    path = tmp_path / "boxes.csv"
    path.write_text("1,2,3,4\n")
    with pytest.raises(SequenceError, match=r"boxes\.csv: unknown input file type"):
        load_video_input(path)


def test_bad_fps_in_meta_json(tmp_path):
    root = _make_otb(tmp_path / "otb", meta={"fps": "fast"})
    with pytest.raises(SequenceError, match=r"meta\.json: field 'fps' must be a positive number"):
        load_video_input(root)


def test_bad_fps_argument(tmp_path):
    with pytest.raises(SequenceError, match=r"fps must be a positive number"):
        load_video_input(_make_otb(tmp_path / "otb"), fps=0)


# ----------------------------------------------------------------- the shared videos
def test_every_shared_video_loads(shared_data):
    folders = sorted(p for p in (shared_data / "frames").iterdir() if p.is_dir())
    assert len(folders) == 13
    for folder in folders:
        meta = json.loads((folder / "meta.json").read_text())
        video = load_video_input(folder)
        assert video.num_frames == meta["frames"], folder.name
        assert [video.width, video.height] == meta["size"], folder.name
        assert video.fps == meta["fps"], folder.name
        assert int(np.isnan(video.boxes[:, 0]).sum()) == meta["nan_rows"], folder.name
        assert video.kind == ("vot" if meta["gt_file"] == "groundtruth.txt" else "otb")


def test_shared_vot_polygon_and_otb_offsets(shared_data):
    bag = load_video_input(shared_data / "frames" / "vot15_bag")
    # first row of groundtruth.txt: 291.83,203.60,396.38,264.29,442.17,185.40,337.62,124.71
    np.testing.assert_allclose(bag.boxes[0], [290.83, 123.71, 442.17 - 291.83, 264.29 - 124.71], atol=1e-9)
    crossing = load_video_input(shared_data / "frames" / "otb_crossing")
    np.testing.assert_allclose(crossing.boxes[0], [204.0, 150.0, 17.0, 50.0])


def test_shared_vid2e_camera_pan(shared_data):
    video = load_video_input(shared_data / "simulator" / "vid2e_camera_pan")
    assert video.kind == "image_folder" and video.boxes is None
    assert (video.width, video.height, video.num_frames) == (240, 180, 161)
    assert video.timestamps_us[0] == 0 and video.timestamps_us[-1] == 298507
    assert np.all(np.diff(video.timestamps_us) > 0)
