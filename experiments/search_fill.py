"""How often a GT interval fills the density cap in the search region (for ``search_reach_us``).

For every GT interval ``(t_{k-1}, t_k]`` of every sequence it counts the events in the search
region around the previous GT box (the region the tracker searches), against the cap's count
``max_search_density x area``. Per sequence it prints the share of intervals that fill the cap,
and the median fill (capped at 1), for the interval alone and for a window reaching back
``--reach-ms`` before ``t_k``.

    python experiments/search_fill.py --dataset /work/out/val_sim [--cap 0.15] [--reach-ms 100]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from siamevent.data.sequence import Sequence, is_sequence_dir
from siamevent.geometry import density_limit, latest_in_region, search_region_size


def fill(stream, box, t0: int, t1: int, cap: float) -> float:
    """The events of ``(t0, t1]`` in the search region of ``box``, as a share of the cap's count (at most 1)."""
    x, y, w, h = (float(v) for v in box)
    sw, sh = search_region_size(w, h)
    limit = density_limit(sw, sh, cap)
    window = stream.slice_time_right_closed(t0, t1)
    found, _, _ = latest_in_region(window.x, window.y, x + w / 2.0, y + h / 2.0, sw, sh, limit)
    return found / limit


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, required=True, help="folder of simulated sequence directories")
    parser.add_argument("--cap", type=float, default=0.15, help="events per pixel (the fast preset's 0.15)")
    parser.add_argument("--reach-ms", type=float, default=100.0, help="the longer window, in ms")
    args = parser.parse_args()
    reach_us = int(round(args.reach_ms * 1000))
    print(f"{'sequence':26s} {'median w':>8s} {'fills, interval':>15s} {'median':>6s} "
          f"{f'fills, {args.reach_ms:g} ms':>15s} {'median':>6s}")
    for path in sorted(p for p in args.dataset.iterdir() if is_sequence_dir(p)):
        sequence = Sequence(path)
        stream, ts, gt = sequence.events(), sequence.timestamps_us, sequence.groundtruth
        rows = [k for k in range(1, len(ts)) if np.all(np.isfinite(gt[k - 1])) and gt[k - 1][2] > 0 and gt[k - 1][3] > 0]
        own = np.array([fill(stream, gt[k - 1], int(ts[k - 1]), int(ts[k]), args.cap) for k in rows])
        reached = np.array([fill(stream, gt[k - 1], min(int(ts[k - 1]), int(ts[k]) - reach_us), int(ts[k]), args.cap)
                            for k in rows])
        print(f"{path.name:26s} {np.median(gt[:, 2]):8.1f} {np.mean(own >= 1):15.2f} {np.median(own):6.2f} "
              f"{np.mean(reached >= 1):15.2f} {np.median(reached):6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
