"""The target regions of a dataset's ground truth against a region floor (``ModelConfig.min_region_frac``).

For each sequence it prints the sensor's longer side, the floor in pixels, the smallest and
median geometric-mean side of the GT target regions (w + p) x (h + p), and the share of GT rows
whose region the floor would enlarge: which videos a floor changes at all.

    python experiments/region_sides.py /work/out/val_sim --frac 0.1
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from siamevent.data.sequence import Dataset
from siamevent.geometry import target_region_size


def region_sides(boxes: np.ndarray) -> np.ndarray:
    """Geometric-mean side of each valid box's target region."""
    valid = np.all(np.isfinite(boxes), axis=1) & np.all(boxes[:, 2:] > 0, axis=1)
    return np.array([math.sqrt(math.prod(target_region_size(w, h))) for w, h in boxes[valid, 2:]])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", help="a folder of sequence directories")
    parser.add_argument("--frac", type=float, default=0.1, help="the floor, a fraction of the sensor's longer side")
    args = parser.parse_args(argv)
    print(f"{'sequence':28s} {'sensor':>6s} {'floor':>6s} {'min side':>9s} {'median':>7s} {'floored':>8s}")
    for sequence in Dataset(args.dataset):
        floor = args.frac * max(sequence.width, sequence.height)
        sides = region_sides(np.asarray(sequence.groundtruth, dtype=np.float64))
        print(f"{sequence.name:28s} {max(sequence.width, sequence.height):6d} {floor:6.1f} {sides.min():9.1f} "
              f"{np.median(sides):7.1f} {np.mean(sides < floor):8.2f}")


if __name__ == "__main__":
    main()
