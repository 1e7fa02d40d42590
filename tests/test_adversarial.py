"""Adversarial tests that stay: mutated files for every reader, fuzzed CLI arguments, kill -9.

Properties (issue #12):

* a damaged file gives a clean ``SiamEventError``, or a documented warning with a valid
  prefix; never another exception, a hang, or an empty result without a warning;
* any argument list gives an integer exit code and, on failure, a last stderr line
  ``siamevent CMD: error: ...`` (ours or argparse's), never a traceback;
* a run killed at any moment leaves the old result or the new one whole, and the next
  run succeeds.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from siamevent.cli import main
from siamevent.data.sequence import Sequence
from siamevent.errors import SiamEventError
from siamevent.events.container import EventStream
from siamevent.events.formats.common import EmptyEventFileWarning, LibraryMessageWarning, TruncatedFileWarning
from siamevent.events.io import iter_event_chunks, read_events, write_events

#: what a damaged file may warn with (docs/formats.md, "Bad input"); sorting is not among them
DOCUMENTED_WARNINGS = (TruncatedFileWarning, EmptyEventFileWarning, LibraryMessageWarning)
READ_TIME_LIMIT_S = 30
REAL_FILES = ["aedat2/jaer_dvs128_pen_short.aedat", "aedat4/tonic_sample.aedat4", "dat/tonic_sample_ncars.dat",
              "evt2/faery_evt2.raw", "evt3/expelliarmus_evt3_sample.raw", "es/faery_dvs.es"]


@contextlib.contextmanager
def time_limit(seconds: int):
    """Fail instead of hanging (SIGALRM: the tests run on Linux)."""

    def expire(signum, frame):
        raise TimeoutError(f"a reader ran for more than {seconds} s on a damaged file")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def check_reader_property(path: Path) -> str:
    """Read ``path`` whole and in chunks; return what happened, asserting the property."""
    outcomes = []
    for read in (lambda: len(read_events(path)), lambda: sum(len(c) for c in iter_event_chunks(path, 4_096))):
        with warnings.catch_warnings(record=True) as caught, time_limit(READ_TIME_LIMIT_S):
            warnings.simplefilter("always")
            try:
                count = read()
            except SiamEventError as exc:
                assert str(path) in str(exc) and "\n" not in str(exc) and len(str(exc)) < 1_000
                outcomes.append("error")
                continue
        documented = [w for w in caught if issubclass(w.category, DOCUMENTED_WARNINGS)]
        assert len(documented) == len(caught), [str(w.message) for w in caught]
        if count == 0:
            assert documented, f"{path}: 0 events without a warning"
        outcomes.append("warned" if documented else "read")
    return "/".join(outcomes)


def written_fixtures(folder: Path) -> list[Path]:
    """Small files of every format our writers produce (and a tonic-style .npy)."""
    rng = np.random.default_rng(7)
    n = 2_000
    stream = EventStream.from_arrays(rng.integers(0, 64, n), rng.integers(0, 48, n),
                                     np.sort(rng.integers(0, 500_000, n)), rng.integers(0, 2, n), 64, 48)
    paths = []
    for suffix in (".h5", ".npz", ".txt", ".csv"):
        write_events(stream, folder / f"written{suffix}")
        paths.append(folder / f"written{suffix}")
    structured = np.rec.fromarrays([stream.x, stream.y, stream.t, stream.p], names="x,y,t,p")
    np.save(folder / "written.npy", structured)
    paths.append(folder / "written.npy")
    return paths


def mutations(data: bytes, seed: int):
    """Truncations at every kind of boundary, byte flips and zeroed blocks, named."""
    rng = random.Random(seed)
    header_end = data.find(b"\n", 0, 4096) + 1
    for name, cut in [("header", max(header_end // 2, 1)), ("after-header", header_end),
                      ("record+1", header_end + 1), ("record+3", header_end + 3), ("half", len(data) // 2),
                      ("last-1", len(data) - 1), ("random", rng.randrange(1, len(data)))]:
        if 0 < cut < len(data):
            yield f"cut-{name}", data[:cut]
    for flips in (1, 16):
        flipped = bytearray(data)
        for _ in range(flips):
            i = rng.randrange(len(flipped))
            flipped[i] ^= 1 << rng.randrange(8)
        yield f"flip{flips}", bytes(flipped)
    for size in (64, 4096):
        zeroed = bytearray(data)
        start = rng.randrange(len(data))
        zeroed[start:start + size] = bytes(len(zeroed[start:start + size]))
        yield f"zero{size}", bytes(zeroed)


def test_every_reader_survives_mutations(shared_data, tmp_path):
    sources = [shared_data / "events" / relative for relative in REAL_FILES] + written_fixtures(tmp_path)
    seen = {}
    for index, source in enumerate(sources):
        data = source.read_bytes()
        assert check_reader_property(source) == "read/read"  # the clean file is clean
        for name, mutated in mutations(data, seed=index):
            path = tmp_path / f"mutant{source.suffix}"
            path.write_bytes(mutated)
            seen[(source.suffix, name)] = check_reader_property(path)
    # every kind of mutation was tried on every format, and damage was noticed, not ignored
    assert {suffix for suffix, _ in seen} == {s.suffix for s in sources}
    assert sum("error" in outcome or "warned" in outcome for outcome in seen.values()) > len(seen) // 2


@pytest.mark.parametrize("wrong", [".aedat4", ".aedat", ".raw", ".dat", ".es", ".h5", ".npz", ".npy", ".txt"])
def test_wrong_extension_is_an_error_or_a_warned_read(shared_data, tmp_path, wrong):
    for source in [shared_data / "events" / "evt3" / "expelliarmus_evt3_sample.raw", *written_fixtures(tmp_path)]:
        if source.suffix == wrong or {source.suffix, wrong} <= {".txt", ".csv"}:
            continue  # the same format under its other name
        path = tmp_path / f"renamed{wrong}"
        path.write_bytes(source.read_bytes())
        outcome = check_reader_property(path)
        assert outcome.startswith("error") or "warned" in outcome, (source.name, wrong, outcome)


# ------------------------------------------------------------ CLI fuzzing
BAD_VALUES = ["", "-", "--", "nan", "inf", "-inf", "1e999", "-1", "0", "1e-5", "-10,-10,20,20", "1,2,3",
              "a,b,c,d", "x" * 5_000, "/nonexistent/file.h5", "/dev/null", "ü", "1,2,3,4,5", "1e5,1e5,1,1"]
FUZZ = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def cli_inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    rng = np.random.default_rng(0)
    n = 3_000
    stream = EventStream.from_arrays(rng.integers(0, 64, n), rng.integers(0, 48, n),
                                     np.sort(rng.integers(0, 200_000, n)), rng.integers(0, 2, n), 64, 48)
    write_events(stream, root / "events.h5")
    (root / "ts.txt").write_text("10000\n20000\n30000\n")
    return root


def assert_one_line_failure(command: str, code, err: str) -> None:
    assert isinstance(code, int)
    assert "Traceback" not in err
    if code != 0:
        lines = [line for line in err.splitlines() if line.strip()]
        assert lines, "a failure printed nothing"
        ours = [line for line in lines if line.startswith(f"siamevent {command}: error: ")]
        # ours: exactly one line; argparse's: usage lines, then its own "siamevent CMD: error:" line
        assert ours and (len(lines) == 1 or lines[0].startswith("usage:")), lines[:3]
        assert len(ours[-1]) < 1_000


def fuzz_run(capsys, command: str, argv: list[str], cwd) -> None:
    """Run in ``cwd``: a fuzzed relative path (``--out a,b,c,d``) must not land in the checkout."""
    capsys.readouterr()
    before = os.getcwd()
    os.chdir(cwd)
    try:
        code = main([command, *argv])
    finally:
        os.chdir(before)
    assert_one_line_failure(command, code, capsys.readouterr().err)


OPTIONS = {
    "track": ["--init", "--every-ms", "--timestamps", "--out", "--config", "--threads", "--tracker-set", "--video"],
    "simulate": ["--out", "--threshold", "--fps", "--upsample-fps", "--refractory-us", "--noise-rate", "--workers"],
    "evaluate": ["--dataset", "--trackers", "--out", "--workers", "--sequences", "--speed-factor", "--tracker-set"],
    "train": ["--config", "--out", "--epochs", "--epoch-size", "--set", "--data"],
}


def argv_strategy(command: str, positional: list[str]):
    pairs = st.lists(st.tuples(st.sampled_from(OPTIONS[command]), st.sampled_from(BAD_VALUES)), max_size=4)
    return st.tuples(st.sampled_from(positional), pairs)


@FUZZ
@given(data=st.data())
def test_fuzz_track(cli_inputs, tmp_path, capsys, data):
    positional, pairs = data.draw(argv_strategy("track", [str(cli_inputs / "events.h5"), "/nonexistent", ""]))
    argv = [positional, "--out", str(tmp_path / "boxes.txt"), "--timestamps", str(cli_inputs / "ts.txt")]
    for flag, value in pairs:
        argv += [flag, value]
    fuzz_run(capsys, "track", argv, tmp_path)


@FUZZ
@given(data=st.data())
def test_fuzz_simulate(tmp_path, capsys, data):
    positional, pairs = data.draw(argv_strategy("simulate", ["/nonexistent", str(tmp_path), "x.mp4"]))
    argv = [positional, "--out", str(tmp_path / "seq")]
    for flag, value in pairs:
        argv += [flag, value]
    fuzz_run(capsys, "simulate", argv, tmp_path)


@FUZZ
@given(data=st.data())
def test_fuzz_evaluate(tmp_path, capsys, data):
    _, pairs = data.draw(argv_strategy("evaluate", ["-"]))
    argv = ["--dataset", str(tmp_path / "none"), "--trackers", "kcf", "--out", str(tmp_path / "out")]
    for flag, value in pairs:
        argv += [flag, value]
    fuzz_run(capsys, "evaluate", argv, tmp_path)


@FUZZ
@given(data=st.data(), bad_set=st.sampled_from(["train.lr_initial=nan", "train.lr_initial=.inf", "model.bins=[1,",
                                                "model.exemplar_size=100", "nokey=1", "train.batch_size=0"]))
def test_fuzz_train(tmp_path, capsys, data, bad_set):
    _, pairs = data.draw(argv_strategy("train", ["-"]))
    # one invalid --set always, so no fuzzed combination starts a real training run
    argv = ["--config", "fast", "--out", str(tmp_path / "run"), "--set", bad_set]
    for flag, value in pairs:
        argv += [flag, value]
    fuzz_run(capsys, "train", argv, tmp_path)


def test_scientific_notation_in_set_and_tracker_set():
    from siamevent.cli import build_parser
    from siamevent.cli.train import build_config
    from siamevent.tracking.config import parse_tracker_overrides

    args = build_parser().parse_args(["train", "--config", "fast", "--out", "x", "--set", "train.lr_final=1e-5"])
    assert build_config(args).train.lr_final == 1e-5
    assert parse_tracker_overrides(["max_search_density=1.5E-1"]) == {"max_search_density": 0.15}


# ------------------------------------------------------------ kill -9
def _cli(*argv) -> list[str]:
    return [sys.executable, "-m", "siamevent.cli", *argv]


def _run_and_kill(command: list[str], delay_s: float = 0.0, when=None) -> bool:
    """Start ``command``, SIGKILL it after ``delay_s`` or once ``when()`` holds; True if it was killed."""
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    time.sleep(delay_s)
    while when is not None and not when() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    killed = process.poll() is None
    if killed:
        os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=120)
    return killed


@pytest.fixture
def longer_video(tmp_path):
    """An OTB folder long enough (40 frames, upsampled) that a kill lands mid-simulation."""
    root = tmp_path / "video"
    (root / "img").mkdir(parents=True)
    for k in range(40):
        image = np.full((64, 96, 3), 40, np.uint8)
        image[20:44, 5 + 2 * k:29 + 2 * k] = 230
        cv2.imwrite(str(root / "img" / f"{k + 1:06d}.jpg"), image)
    (root / "groundtruth_rect.txt").write_text("".join(f"{6 + 2 * k},21,24,24\n" for k in range(40)))
    return root


@pytest.mark.slow
def test_kill_during_simulate_overwrite_keeps_a_whole_sequence(longer_video, tmp_path):
    out = tmp_path / "seq"
    assert subprocess.run(_cli("simulate", str(longer_video), "--out", str(out), "--no-blur", "--threshold", "0.3"),
                          capture_output=True, timeout=300).returncode == 0
    old_events = Sequence(out).meta["num_events"]
    command = _cli("simulate", str(longer_video), "--out", str(out), "--overwrite", "--no-blur")
    staging = lambda: any(tmp_path.glob(".seq.staging.*"))  # noqa: E731 - mid-simulation
    assert _run_and_kill(command, when=staging), "the run ended before the kill"
    assert any(tmp_path.glob(".seq.staging.*"))  # the killed run's staging is left...
    for delay in (0.5, 1.5, 3.0, 5.0):
        _run_and_kill(command, delay)
        sequence = Sequence(out)  # whole: loads, and its events read
        assert len(read_events(sequence.events_path)) == sequence.meta["num_events"]
        assert sequence.meta["num_events"] in (old_events, sequence.meta["num_events"])
    finished = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert finished.returncode == 0, finished.stderr
    assert Sequence(out).meta["simulator"]["threshold_pos"] == 0.15
    # ...and removed by the next run: nothing of the killed runs is left beside the sequence
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq", "video"]


@pytest.mark.slow
def test_kill_during_evaluate_then_resume(tmp_path):
    from test_evaluate_cli import make_dataset

    # Enough sequences that the run outlasts the moment two results exist by far, even when the
    # polling test process gets a core only now and then on a loaded machine.
    names = tuple("abcdefghijkl")
    dataset = make_dataset(tmp_path / "data", names=names)
    out = tmp_path / "out"
    command = _cli("evaluate", "--dataset", str(dataset), "--trackers", "kcf,csrt", "--out", str(out),
                   "--workers", "1")
    some_results = lambda: len(list(out.glob("*/*_time.txt"))) >= 2  # noqa: E731 - mid-run
    assert _run_and_kill(command, when=some_results), "the run ended before the kill"
    for delay in (1.0, 2.5, 4.0):
        _run_and_kill(command, delay)
        if (out / "results.json").exists():
            json.loads((out / "results.json").read_text())  # whole, never half written
        for boxes in out.glob("*/*.txt"):
            if boxes.name.startswith("."):
                continue  # a kill mid-write leaves its temporary; the next run removes it (checked below)
            rows = [line.split(",") for line in boxes.read_text().splitlines()]
            assert rows and len({len(row) for row in rows}) == 1, boxes  # whole, never half written
    finished = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert finished.returncode == 0, finished.stderr
    results = json.loads((out / "results.json").read_text())
    assert set(results["trackers"]) == {"kcf", "csrt"} and results["sequences"] == list(names)
    assert not list(out.glob(".*.tmp*"))
