"""Outputs, memory and small CLI defects: locked train runs, timestamps outside the recording,
bounded windows on large files, the streamed .npz writer, evaluate's float options, --weights
folders and ONNX exports, truncated EVT 2.0 files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from siamevent.cli import main
from siamevent.io_utils import exclusive_lock

from test_hardening import one_error_line, small_stream


# ------------------------------------------------ train locks its --out
def test_train_into_a_locked_out_fails_at_once_naming_the_holder(tmp_path, capsys):
    from siamevent.training.trainer import LOCK_FILE

    out = tmp_path / "run"
    with exclusive_lock(out / LOCK_FILE, "--out elsewhere"):
        code = main(["train", "--config", "fast", "--out", str(out), "--epochs", "1", "--epoch-size", "2",
                     "--no-progress"])
    assert code == 1
    line = one_error_line(capsys, "train")
    assert "another siamevent run" in line and f"pid {os.getpid()}" in line
    assert not (out / "train_log.jsonl").exists()


def test_train_recovers_the_lock_of_a_killed_run_and_its_temporaries(tmp_path):
    from siamevent.errors import CheckpointError
    from siamevent.training.config import load_experiment_config
    from siamevent.training.trainer import LOCK_FILE, train

    out = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from siamevent.io_utils import exclusive_lock\n"
         f"with exclusive_lock({str(out / LOCK_FILE)!r}, 'x'):\n    print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        stale = out / ".last.pt.abcd1234.tmp.pt"
        stale.write_bytes(b"half a checkpoint")
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait(10)
    finally:
        holder.kill()
        holder.stdout.close()
    assert (out / LOCK_FILE).exists()  # kill -9 leaves the file; its lock died with the process
    # past the lock: the run fails only on what --resume needs
    with pytest.raises(CheckpointError, match="last.pt"):
        train(load_experiment_config("fast"), out, resume=True, progress=False)
    assert not stale.exists()
    assert not (out / LOCK_FILE).exists()
