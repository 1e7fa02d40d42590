"""Peak memory of ``siamevent track`` on a large event file: does it stay bounded?

Writes a generated file (HDF5, or with ``--format npy`` a tonic-style structured ``.npy``) of
``--events`` events (10^8 by default: uniform noise on a 640x480 sensor at ``--rate`` events/s,
plus a bright square moving through it) chunk by chunk into ``--cache`` (default: a
``siamevent-bench-memory`` folder in the system temp folder), where later runs with the same
``--events``, ``--rate`` and ``--format`` reuse it. It then runs

    siamevent track FILE --init X,Y,W,H --timestamps TS.txt --out BOXES.txt --threads 1

in a subprocess and prints the subprocess's peak resident memory
(``getrusage(RUSAGE_CHILDREN).ru_maxrss``, measured in a wrapper process that runs only that
one command):

* by default for boxes ``--every-ms`` apart over the first ``--track-seconds`` of the file;
* with ``--gap-s S`` for boxes S seconds apart over the whole file, and then, in the same run,
  the default command as the baseline (what one short step needs), with the ratio of the two.
  ``--compare-whole-window`` adds the same boxes tracked with
  ``--tracker-set max_search_density=0``: without a density cap every event of each gap reaches
  the search, so that run holds each whole gap, as every configuration did before windows were
  read by their tail.

``--compare-whole-read`` also measures a subprocess that only calls ``read_events(FILE)``, what
tracking used to do first. ``--clean`` deletes the cached file at the end.

    python benchmarks/bench_memory.py                 # 10^8 events, 199 boxes over 2 s
    python benchmarks/bench_memory.py --rate 5e6 --gap-s 10 --compare-whole-window
    python benchmarks/bench_memory.py --events 2e7 --compare-whole-read
    python benchmarks/bench_memory.py --format npy --compare-whole-read
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

WIDTH, HEIGHT = 640, 480
WRITE_CHUNK = 2_000_000
SQUARE = 40


def write_recording(path: Path, num_events: int, rate_hz: float, seed: int = 0) -> float:
    """Write ``num_events`` events at ``rate_hz`` (HDF5 or ``.npy`` by ``path``'s suffix); returns the duration in seconds."""
    with _writer(path, num_events) as append:
        _generate(append, num_events, rate_hz, seed)
    return num_events / rate_hz


@contextlib.contextmanager
def _writer(path: Path, num_events: int):
    from siamevent.events.container import TONIC_DTYPE
    from siamevent.events.hdf5 import hdf5_event_writer

    if path.suffix == ".h5":
        with hdf5_event_writer(path, WIDTH, HEIGHT) as append:
            yield append
        return
    array = np.lib.format.open_memmap(path, mode="w+", dtype=TONIC_DTYPE, shape=(num_events,))
    written = 0

    def append(stream):
        nonlocal written
        part = array[written:written + len(stream)]
        for field in ("x", "y", "t", "p"):
            part[field] = getattr(stream, field)
        written += len(stream)

    yield append
    array.flush()
    del array


def _generate(append, num_events: int, rate_hz: float, seed: int) -> None:
    from siamevent.events.container import EventStream

    rng = np.random.default_rng(seed)
    step_us = 1e6 / rate_hz
    for start in range(0, num_events, WRITE_CHUNK):
        n = min(WRITE_CHUNK, num_events - start)
        t = np.floor((start + np.arange(n)) * step_us).astype(np.int64)
        x = rng.integers(0, WIDTH, n)
        y = rng.integers(0, HEIGHT, n)
        # a fifth of the events lie on the edges of a square moving right at 50 px/s
        on_square = rng.random(n) < 0.2
        cx = 100 + (t[on_square] * 5e-5) % (WIDTH - 200)
        side = rng.integers(0, 4, on_square.sum())
        along = rng.uniform(-SQUARE / 2, SQUARE / 2, on_square.sum())
        ex = np.where(side < 2, cx + np.where(side == 0, -1, 1) * SQUARE / 2, cx + along)
        ey = np.where(side < 2, HEIGHT / 2 + along, HEIGHT / 2 + np.where(side == 2, -1, 1) * SQUARE / 2)
        x[on_square] = np.clip(np.rint(ex), 0, WIDTH - 1)
        y[on_square] = np.clip(np.rint(ey), 0, HEIGHT - 1)
        append(EventStream.from_arrays(x, y, t, rng.integers(0, 2, n), WIDTH, HEIGHT))


def peak_rss_bytes(command: list[str]) -> tuple[int, float]:
    """Peak RSS of ``command``, measured in a wrapper that waits for it alone; and its seconds."""
    wrapper = (
        "import resource, subprocess, sys, time\n"
        "start = time.perf_counter()\n"
        "code = subprocess.run(sys.argv[1:]).returncode\n"
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, time.perf_counter() - start, code)\n"
    )
    out = subprocess.run([sys.executable, "-c", wrapper, *command], capture_output=True, text=True, check=True)
    kib, seconds, code = out.stdout.split()[-3:]
    if int(code) != 0:
        raise SystemExit(f"command failed ({code}): {' '.join(command)}\n{out.stderr[-2000:]}")
    return int(kib) * 1024, float(seconds)


def cached_recording(folder: Path, num_events: int, rate_hz: float, suffix: str) -> Path:
    """The generated file for these settings in ``folder``, written (atomically) only if absent."""
    from siamevent.io_utils import atomic_path

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"large-{num_events:.3g}ev-{rate_hz:.3g}hz.{suffix}"
    if path.exists():
        print(f"reusing {path} ({path.stat().st_size / 2**30:.2f} GiB)")
        return path
    start = time.perf_counter()
    with atomic_path(path) as tmp:  # an interrupted run leaves no half-written multi-GB file behind
        duration = write_recording(tmp, num_events, rate_hz)
    print(f"wrote {num_events:,} events ({duration:.1f} s of recording, "
          f"{path.stat().st_size / 2**30:.2f} GiB) in {time.perf_counter() - start:.1f} s: {path}")
    return path


def track_peak(path: Path, folder: Path, label: str, times: np.ndarray, extra=()) -> int:
    """Run ``siamevent track`` on ``path`` at ``times``; print and return its peak RSS."""
    (folder / "ts.txt").write_text("".join(f"{t}\n" for t in times))
    init = f"{100 - SQUARE // 2 - 4},{HEIGHT // 2 - SQUARE // 2 - 4},{SQUARE + 8},{SQUARE + 8}"
    track = [sys.executable, "-m", "siamevent.cli", "track", str(path), "--init", init,
             "--timestamps", str(folder / "ts.txt"), "--out", str(folder / "boxes.txt"), "--threads", "1", *extra]
    print("command:", " ".join(["siamevent", *track[3:]]))
    peak, seconds = peak_rss_bytes(track)
    print(f"siamevent track, {label}: peak RSS {peak / 2**20:,.0f} MiB ({seconds:.1f} s)")
    return peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--events", type=float, default=1e8, help="events in the file (default 1e8)")
    parser.add_argument("--rate", type=float, default=1e6, help="events per second (default 1e6)")
    parser.add_argument("--track-seconds", type=float, default=2.0, help="span tracked from the start (default 2)")
    parser.add_argument("--every-ms", type=float, default=10.0, help="box interval (default 10 ms)")
    parser.add_argument("--gap-s", type=float, default=None,
                        help="boxes this many seconds apart over the whole file, against the default as baseline")
    parser.add_argument("--compare-whole-window", action="store_true",
                        help="with --gap-s: also track the same boxes without a density cap (each whole gap)")
    parser.add_argument("--compare-whole-read", action="store_true", help="also measure read_events(FILE)")
    parser.add_argument("--format", choices=("h5", "npy"), default="h5", help="file format (default h5)")
    parser.add_argument("--cache", default=None,
                        help="folder for the generated file, reused by later runs "
                             "(default: siamevent-bench-memory in the system temp folder)")
    parser.add_argument("--clean", action="store_true", help="delete the generated file at the end")
    args = parser.parse_args()

    cache = Path(args.cache) if args.cache else Path(tempfile.gettempdir()) / "siamevent-bench-memory"
    path = cached_recording(cache, int(args.events), args.rate, args.format)
    folder = Path(tempfile.mkdtemp(prefix="siamevent-bench-memory-run-"))
    try:
        short = np.arange(20_000, int(args.track_seconds * 1e6) + 1, int(args.every_ms * 1000))
        short_label = f"{len(short)} boxes {args.every_ms:g} ms apart over the first {args.track_seconds:g} s"
        if args.gap_s is None:
            track_peak(path, folder, short_label, short)
        else:
            duration_us = int(args.events / args.rate * 1e6)
            gaps = np.arange(20_000, duration_us + int(args.gap_s * 1e6), int(args.gap_s * 1e6))  # to the end
            gap_label = f"{len(gaps)} boxes {args.gap_s:g} s apart over {duration_us / 1e6:g} s"
            peak = track_peak(path, folder, gap_label, gaps)
            baseline = track_peak(path, folder, f"baseline, {short_label}", short)
            print(f"ratio, boxes {args.gap_s:g} s apart / baseline: {peak / baseline:.2f}")
            if args.compare_whole_window:
                whole = track_peak(path, folder, f"{gap_label}, no density cap (each whole gap)", gaps,
                                   ("--tracker-set", "max_search_density=0"))
                print(f"ratio, boxes {args.gap_s:g} s apart / the same without a density cap: {peak / whole:.2f}")
        if args.compare_whole_read:
            read = [sys.executable, "-c", f"from siamevent.events.io import read_events; read_events({str(path)!r})"]
            peak_read, seconds_read = peak_rss_bytes(read)
            print(f"read_events of the whole file: peak RSS {peak_read / 2**20:,.0f} MiB ({seconds_read:.1f} s)")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
        if args.clean:
            path.unlink(missing_ok=True)


if __name__ == "__main__":
    main()
