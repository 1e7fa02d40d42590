"""Event density per update window around the ground-truth target, per sequence of a dataset.

For each GT row k >= 1, it counts the events of ``(t_{k-1}, t_k]`` (the tracker's
default window) inside the search region and the target region, both centred on
the GT box, and prints per sequence the window length and the median and 90th-percentile
events per pixel. It measures how far a dataset's input sits from the densities the network
was trained on (docs/tracking.md, "One update").

    python experiments/event_density.py $OUT/shared_sim $OUT/gen_test
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from siamevent.data.sequence import Dataset
from siamevent.geometry import search_region_size, target_region_size
from siamevent.tracking.edge_detector import count_region_events
from siamevent.training.config import preset


def sequence_densities(sequence, exemplar_size: int, instance_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Events per pixel of each window in the search region and in the target region."""
    stream, ts, gt = sequence.events(), sequence.timestamps_us, sequence.groundtruth
    search, target = [], []
    for k in range(1, len(ts)):
        x, y, w, h = gt[k]
        if not (np.all(np.isfinite(gt[k])) and w > 0 and h > 0):
            continue
        window = stream.slice_time_right_closed(int(ts[k - 1]), int(ts[k]))
        cx, cy = x + w / 2.0, y + h / 2.0
        for sizes, out in ((search_region_size(w, h, exemplar_size, instance_size), search),
                           (target_region_size(w, h), target)):
            out.append(count_region_events(window, cx, cy, *sizes) / (sizes[0] * sizes[1]))
    return np.asarray(search), np.asarray(target)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("datasets", nargs="+", help="directories of sequence directories")
    parser.add_argument("--config", default="fast", help="model preset whose crop sizes define the search region")
    args = parser.parse_args()
    model = preset(args.config).model
    print(f"{'sequence':<26} {'window ms':>9} {'search med':>10} {'search p90':>10} {'target med':>10}")
    for directory in args.datasets:
        for sequence in Dataset(directory):
            search, target = sequence_densities(sequence, model.exemplar_size, model.instance_size)
            if not len(search):
                print(f"{sequence.name:<26} no valid GT rows", file=sys.stderr)
                continue
            window_ms = float(np.median(np.diff(sequence.timestamps_us))) / 1e3
            print(f"{sequence.name:<26} {window_ms:>9.1f} {np.median(search):>10.3f} "
                  f"{np.percentile(search, 90):>10.3f} {np.median(target):>10.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
