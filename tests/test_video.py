"""Videos: H.264 that browsers play, a caption with the scale, boxes drawn by state, and outputs
that are refused rather than redirected."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from siamevent.cli import main
from siamevent.events.io import write_events
from siamevent.tracking import render
from test_tracker import moving_square


@pytest.fixture(scope="module")
def events_file(tmp_path_factory):
    stream, boxes, ts = moving_square(num_steps=4)
    path = tmp_path_factory.mktemp("video") / "events.h5"
    write_events(stream, path)
    return {"path": path, "stream": stream, "boxes": boxes, "ts": ts}


def probe(path: Path) -> dict:
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        context = stream.codec_context
        frames = [frame.to_ndarray(format="bgr24") for frame in container.decode(stream)]
        return {"codec": context.name, "pix_fmt": context.pix_fmt, "frames": frames}


def test_mp4_is_h264_yuv420p_with_its_index_first_and_every_frame_decodes(events_file, tmp_path):
    out = tmp_path / "v.mp4"
    ts = events_file["ts"]
    states = ["tracked", "tracked", "uncertain", "lost", "tracked"]
    written = render.render_video(events_file["stream"], ts, out, boxes=events_file["boxes"], states=states,
                                  confidence=[1.0, 0.9, 0.3, 0.05, 0.8], scale=3)
    assert written == out
    video = probe(out)
    assert video["codec"] == "h264" and video["pix_fmt"] == "yuv420p"
    assert len(video["frames"]) == len(ts)
    # 128x96 at 3x, plus the caption strip: even sizes, as yuv420p needs
    assert video["frames"][0].shape == (96 * 3 + render.CAPTION_HEIGHT, 128 * 3, 3)
    data = out.read_bytes()
    assert 0 <= data.find(b"moov") < data.find(b"mdat"), "+faststart puts the index before the media"


def test_odd_frame_sizes_are_padded_for_yuv420p(tmp_path):
    from siamevent.events import EventStream

    stream = EventStream.from_arrays(np.array([1, 2]), np.array([1, 2]), np.array([10, 20]), np.array([1, 0]), 35, 27)
    render.render_video(stream, [10, 20], tmp_path / "odd.mp4", scale=1)
    assert probe(tmp_path / "odd.mp4")["frames"][0].shape[:2] == (28 + render.CAPTION_HEIGHT, 36)


def test_without_pyav_opencv_writes_mp4v_and_says_so(events_file, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "av", None)  # `import av` raises ImportError
    with pytest.warns(UserWarning, match="pip install av"):
        render.render_video(events_file["stream"], events_file["ts"], tmp_path / "v.mp4", scale=1)
    monkeypatch.undo()
    assert probe(tmp_path / "v.mp4")["codec"] == "mpeg4"


def test_an_unknown_video_extension_is_refused_and_an_existing_gif_survives(events_file, tmp_path, capsys):
    keep = tmp_path / "keep.gif"
    keep.write_text("precious\n")
    rc = main(["render", str(events_file["path"]), "--every-ms", "50", "--out", str(tmp_path / "keep.xyz")])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and len(err.splitlines()) == 1 and "unknown video type '.xyz'" in err
    assert keep.read_text() == "precious\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.gif"]


def test_track_refuses_a_bad_video_name_before_tracking(events_file, tmp_path, capsys, monkeypatch):
    from siamevent.tracking.siamevent_tracker import SiamEventTracker

    monkeypatch.setattr(SiamEventTracker, "track", lambda *a, **k: pytest.fail("tracked before --video was checked"))
    rc = main(["track", str(events_file["path"]), "--init", "40,30,20,20", "--every-ms", "20",
               "--out", str(tmp_path / "b.txt"), "--video", str(tmp_path / "v.avi")])
    assert rc == 1 and "unknown video type '.avi'" in capsys.readouterr().err
    assert not (tmp_path / "b.txt").exists()


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full on this system")
def test_a_device_is_refused_as_a_video_and_nothing_is_created_beside_it(events_file, capsys):
    if Path("/dev/full.gif").exists():
        pytest.skip("/dev/full.gif exists already; this test must not touch it")
    rc = main(["render", str(events_file["path"]), "--every-ms", "50", "--out", "/dev/full"])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and len(err.splitlines()) == 1 and "unknown video type" in err
    assert not Path("/dev/full.gif").exists()


def test_a_device_with_a_video_extension_is_refused(tmp_path, monkeypatch):
    from siamevent.io_utils import OutputPathError

    monkeypatch.setattr(render, "is_stream_target", lambda path: True)
    with pytest.raises(OutputPathError, match="device or pipe"):
        render.check_video_path(tmp_path / "v.mp4", "--out")


def test_each_state_is_drawn_its_own_way():
    box = (10, 10, 40, 30)
    images = {}
    for state in ("tracked", "uncertain", "lost"):
        image = np.zeros((80, 80, 3), np.uint8)
        render.draw_tracked_box(image, box, state, 0.42)
        images[state] = image
    top_edge = images["tracked"][10, 10:50]
    assert (top_edge == render.PREDICTION_BGR).all(axis=1).all()
    uncertain_edge = images["uncertain"][10, 10:50]
    on = (uncertain_edge == render.UNCERTAIN_BGR).all(axis=1)
    assert on.any() and not on.all(), "an uncertain box is dashed"
    lost = images["lost"]
    assert tuple(lost[25, 30]) == render.LOST_BGR, "a lost box is crossed out (its diagonals meet at the centre)"
    assert tuple(lost[10, 30]) == render.LOST_BGR and tuple(images["tracked"][25, 30]) == (0, 0, 0)
    assert not (lost == render.PREDICTION_BGR).all(axis=2).any()
    # the label: pixels above the box in the state's colour
    assert (images["uncertain"][:10] != 0).any() and not (images["tracked"][:9] != 0).any()


def test_the_caption_says_the_scale(events_file):
    frames = list(render.render_frames(events_file["stream"], events_file["ts"], scale=2, caption=True))
    assert frames[0].shape[0] == 96 * 2 + render.CAPTION_HEIGHT
    assert (frames[0][-render.CAPTION_HEIGHT:] != 0).any()
    assert render.video_scale(128, 128) == 4 and render.video_scale(640, 480) == 1


def test_a_gif_is_written_under_its_own_name(events_file, tmp_path):
    import imageio.v2 as imageio

    out = render.render_video(events_file["stream"], events_file["ts"], tmp_path / "v.gif", scale=1)
    assert out == tmp_path / "v.gif"
    assert len(imageio.mimread(out)) == len(events_file["ts"])
