"""``siamevent simulate DIR --out OUT`` on a folder of videos: one sequence each, parallel, resumable."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from siamevent.cli import main
from siamevent.data.sequence import Dataset, Sequence, remove_stale_staging
from siamevent.data.simulate_folder import is_video_collection, simulate_folder

WIDTH, HEIGHT, NUM_FRAMES = 40, 30, 4


def _write_video(root, name: str, speed: int) -> None:
    folder = root / name
    (folder / "img").mkdir(parents=True)
    gt = []
    for k in range(NUM_FRAMES):
        image = np.full((HEIGHT, WIDTH, 3), 30, np.uint8)
        x = 4 + speed * k
        image[8:18, x:x + 8] = 230
        cv2.imwrite(str(folder / "img" / f"{k + 1:04d}.png"), image)
        gt.append(f"{x + 1},9,8,10")
    (folder / "groundtruth_rect.txt").write_text("\n".join(gt) + "\n")
    (folder / "meta.json").write_text(json.dumps({"fps": 30}))


@pytest.fixture
def collection(tmp_path):
    root = tmp_path / "videos"
    for name, speed in (("alpha", 3), ("beta", 5), ("gamma", 2)):
        _write_video(root, name, speed)
    (root / "splits.json").write_text(json.dumps({"train": ["alpha", "beta"], "val": ["gamma"]}))
    (root / "README.md").write_text("not a video")
    return root


def test_a_folder_of_videos_is_recognised_and_a_single_video_is_not(collection):
    assert is_video_collection(collection)
    assert not is_video_collection(collection / "alpha")
    assert not is_video_collection(collection / "alpha" / "img")


def test_cli_simulates_every_video_in_parallel_and_skips_complete_ones(collection, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["simulate", str(collection), "--out", str(out), "--workers", "2", "--no-blur"]) == 0
    printed = capsys.readouterr().out
    assert "3 simulated, 0 already complete, 0 failed" in printed and "GiB on disk" in printed
    assert Dataset(out).names == ["alpha", "beta", "gamma"]
    assert Dataset(out, split="train").names == ["alpha", "beta"]  # splits.json travels with the sequences
    single = tmp_path / "single"
    assert main(["simulate", str(collection / "beta"), "--out", str(single), "--no-blur"]) == 0
    np.testing.assert_array_equal(Sequence(out / "beta").events().events, Sequence(single).events().events)

    stamp = (out / "alpha" / "meta.json").stat().st_mtime_ns
    assert main(["simulate", str(collection), "--out", str(out), "--no-blur"]) == 0
    assert "0 simulated, 3 already complete" in capsys.readouterr().out
    assert (out / "alpha" / "meta.json").stat().st_mtime_ns == stamp


def test_a_killed_run_leaves_only_staging_which_the_next_run_removes(collection, tmp_path, capsys):
    out = tmp_path / "out"
    simulate_folder(collection, out, blur_ns=(), progress=False)
    shutil.rmtree(out / "beta")
    # What a kill -9 in the middle of beta leaves: its staging folders, never out/beta itself.
    (out / ".beta.staging.k1ll3d").mkdir()
    (out / ".beta.staging.k1ll3d" / "partial.bin").write_bytes(b"half")
    (out / ".beta.ab12cd34").mkdir()
    (out / ".unrelated").mkdir()
    report = simulate_folder(collection, out, blur_ns=(), progress=False)
    assert sorted(p.name for p in report.removed_staging) == [".beta.ab12cd34", ".beta.staging.k1ll3d"]
    assert [(r.name, r.status) for r in report.results] == [
        ("alpha", "skipped"), ("beta", "simulated"), ("gamma", "skipped")]
    assert (out / ".unrelated").is_dir()  # never delete what we did not create
    assert remove_stale_staging(out, {"beta"}) == []


def test_an_incomplete_or_foreign_output_is_reported_not_overwritten(collection, tmp_path, capsys):
    out = tmp_path / "out"
    (out / "gamma").mkdir(parents=True)
    (out / "gamma" / "notes.txt").write_text("mine")
    assert main(["simulate", str(collection), "--out", str(out), "--no-blur"]) == 1
    captured = capsys.readouterr()
    assert "2 simulated, 0 already complete, 1 failed" in captured.out
    assert "gamma" in captured.err and "not a complete sequence" in captured.err
    assert (out / "gamma" / "notes.txt").read_text() == "mine"


def test_a_broken_video_fails_alone(collection, tmp_path, capsys):
    (collection / "beta" / "groundtruth_rect.txt").write_text("1,2,3,4\n")  # too few rows
    out = tmp_path / "out"
    assert main(["simulate", str(collection), "--out", str(out), "--no-blur", "--workers", "2"]) == 1
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(errors) == 1 and errors[0].startswith("siamevent simulate: error: beta: ") and "GT rows" in errors[0]
    assert Dataset(out).names == ["alpha", "gamma"]


def test_sigterm_stops_a_parallel_run_without_simulating_the_queue(tmp_path):
    root = tmp_path / "videos"
    for k in range(40):
        _write_video(root, f"video{k:02d}", 2 + k % 4)
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "siamevent.cli", "simulate", str(root), "--out", str(out), "--workers", "2",
         "--no-blur"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        deadline = time.monotonic() + 180
        while not (out.is_dir() and any(not p.name.startswith(".") for p in out.iterdir())):
            assert process.poll() is None, process.stderr.read()[-3000:]
            assert time.monotonic() < deadline, "no video was simulated in 180 s"
            time.sleep(0.05)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 128 + signal.SIGTERM, err[-3000:]
    assert err.strip().splitlines()[-1] == "siamevent simulate: terminated" and "Traceback" not in err, err
    done = [p.name for p in out.iterdir() if not p.name.startswith(".")]
    assert 1 <= len(done) < 40  # the queued videos were dropped, not simulated first
    for name in done:  # and what is there is whole: only complete videos are renamed into place
        assert len(Sequence(out / name).groundtruth) == NUM_FRAMES
    report = simulate_folder(root, out, blur_ns=(), progress=False)  # the next run completes the rest
    assert sum(r.status == "skipped" for r in report.results) == len(done)
    assert sum(r.status == "simulated" for r in report.results) == 40 - len(done)
