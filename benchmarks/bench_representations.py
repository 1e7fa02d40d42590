"""Throughput of the event representations, all on the same events in one run.

Measures M events/s for the EST fast path (trilinear kernel and a tabulated
kernel), the learnable EST module (forward, no grad), tonic's ToVoxelGrid, and
our voxel-grid fast path, and prints each one's ratio to tonic and its rate per
CPU-second (robust to other processes holding the cores). The contenders
run round-robin, so load from other processes on a shared machine hits them
alike; each figure is the median over the repeats, after a warm-up call that
also compiles the numba kernels.

    python benchmarks/bench_representations.py            # 2 M events, 346 x 260
    python benchmarks/bench_representations.py --events 200000 --repeats 3

``--compare-with`` adds the EST rows of another version of ``fast.py`` to the
same round-robin, a same-process A/B on the same events:

    git show HEAD:src/siamevent/representations/fast.py > $OUT/fast_before.py
    python benchmarks/bench_representations.py --compare-with $OUT/fast_before.py
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch


def synthetic_events(num_events: int, width: int, height: int, seed: int):
    """Uniformly random pixels and polarities over 1 s, time-sorted (worst case for caches)."""
    rng = np.random.default_rng(seed)
    x = rng.integers(0, width, num_events).astype(np.uint16)
    y = rng.integers(0, height, num_events).astype(np.uint16)
    t = np.sort(rng.integers(0, 1_000_000, num_events)).astype(np.int64)
    p = rng.integers(0, 2, num_events).astype(np.uint8)
    return x, y, t, p


def load_fast_module(path: str):
    """Import another version of ``siamevent.representations.fast`` under a private name."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("fast_under_comparison", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_contenders(x, y, t, p, width: int, height: int, compare_with: str | None = None):
    import tonic

    from siamevent.representations import EventSpikeTensor, FastEmbedder

    est_fast = FastEmbedder.from_name("est")
    est_module = EventSpikeTensor()
    est_table = FastEmbedder.from_module(est_module)
    voxel_fast = FastEmbedder.from_name("voxel2")
    tonic_voxel = tonic.transforms.ToVoxelGrid(sensor_size=(width, height, 2), n_time_bins=2)
    # tonic signs polarity only for an integer p field; building its array is not timed
    tonic_events = np.zeros(len(x), dtype=[("x", "<i8"), ("y", "<i8"), ("t", "<i8"), ("p", "<i8")])
    tonic_events["x"], tonic_events["y"], tonic_events["t"], tonic_events["p"] = x, y, t, p
    module_input = [torch.from_numpy(np.stack([x, y, t, p], axis=1).astype(np.float64))]

    def run_module():
        with torch.no_grad():
            est_module(module_input, height, width)

    contenders = {
        "EST fast path (trilinear)": lambda: est_fast(x, y, t, p, height, width),
        "EST fast path (kernel table)": lambda: est_table(x, y, t, p, height, width),
        "EST module forward (torch)": run_module,
        "voxel2 fast path": lambda: voxel_fast(x, y, t, p, height, width),
        "tonic ToVoxelGrid (2 bins)": lambda: tonic_voxel(tonic_events),
    }
    if compare_with:
        other = load_fast_module(compare_with)
        other_est = other.FastEmbedder.from_name("est")
        other_table = other.FastEmbedder.from_module(est_module)
        contenders["compared: EST trilinear"] = lambda: other_est(x, y, t, p, height, width)
        contenders["compared: EST kernel table"] = lambda: other_table(x, y, t, p, height, width)
    return contenders


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, default=2_000_000)
    parser.add_argument("--width", type=int, default=346)
    parser.add_argument("--height", type=int, default=260)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--slow-repeats", type=int, default=3,
                        help="repeats of the torch module and tonic, which take seconds each")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--compare-with", metavar="FAST_PY",
                        help="another version of siamevent/representations/fast.py to time alongside")
    args = parser.parse_args(argv)

    from siamevent.representations.fast import num_threads

    x, y, t, p = synthetic_events(args.events, args.width, args.height, args.seed)
    contenders = build_contenders(x, y, t, p, args.width, args.height, args.compare_with)
    for run in contenders.values():
        run()
    timings: dict[str, list[float]] = {name: [] for name in contenders}
    cpu_times: dict[str, list[float]] = {name: [] for name in contenders}
    load_before = os.getloadavg()[0]
    slow = ("EST module forward (torch)", "tonic ToVoxelGrid (2 bins)")
    for repeat in range(args.repeats):
        for name, run in contenders.items():
            if name in slow and repeat >= args.slow_repeats:
                continue
            start, cpu_start = time.perf_counter(), time.process_time()
            run()
            timings[name].append(time.perf_counter() - start)
            cpu_times[name].append(time.process_time() - cpu_start)
    load_after = os.getloadavg()[0]

    print(f"{args.events:,} events, {args.width}x{args.height}, median of {args.repeats} "
          f"({args.slow_repeats} for torch and tonic); "
          f"fast-path threads {num_threads()}, torch threads {torch.get_num_threads()}, "
          f"load average {load_before:.1f} -> {load_after:.1f}")
    tonic_rate = args.events / statistics.median(timings["tonic ToVoxelGrid (2 bins)"])
    tonic_cpu_rate = args.events / statistics.median(cpu_times["tonic ToVoxelGrid (2 bins)"])
    # CPU seconds (all threads) do not count time spent waiting for a core another process
    # holds; "cores" is CPU-s per wall-s, how much of the machine a contender actually got
    print(f"{'representation':32s} {'median ms':>10s} {'M events/s':>11s} {'x tonic':>8s} "
          f"{'M ev/CPU-s':>11s} {'x tonic/CPU-s':>14s} {'cores':>6s}")
    rates = {}
    for name, seconds in timings.items():
        median = statistics.median(seconds)
        rate = args.events / median
        cpu_rate = args.events / statistics.median(cpu_times[name])
        rates[name] = rate
        print(f"{name:32s} {median * 1e3:10.1f} {rate / 1e6:11.1f} {rate / tonic_rate:8.1f} "
              f"{cpu_rate / 1e6:11.1f} {cpu_rate / tonic_cpu_rate:14.1f} {rate / cpu_rate:6.2f}")
    est_rate = rates["EST fast path (trilinear)"]
    met = est_rate >= 100e6 and est_rate >= 15 * tonic_rate
    print(f"issue target (EST fast path >= 100 M events/s wall clock and >= 15x tonic): "
          f"{'met' if met else 'not met'} ({est_rate / 1e6:.1f} M events/s, {est_rate / tonic_rate:.1f}x tonic)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
