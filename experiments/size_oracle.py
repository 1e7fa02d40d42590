"""How much of a tracker's overlap loss is its box size, and how much its centre?

For each sequence of one tracker's boxes (a ``siamevent evaluate --out`` folder's ``TRACKER/NAME.txt``
files: under TRE, each sequence's full-length run), it prints the mean IoU against the GT (first
row left out, as the success score leaves it out) of

* the tracker's boxes;
* the GT centre with the tracker's size (what a perfect centre would give);
* the tracker's centre with the GT size (what a perfect size would give);
* the tracker's centre with the first GT row's size (a tracker that never rescales);
* the size bias: the mean log ratio of the tracker's linear size, sqrt(w h), to the GT's
  (positive: boxes too large), and that of the last ten rows (where a drift has gone furthest).

    python experiments/size_oracle.py /work/out/s12/tre4/rd6to10/siamevent --dataset /work/out/val_sim
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from siamevent.evaluation.metrics import iou


def load_boxes(path: Path) -> np.ndarray:
    try:
        return np.loadtxt(path, delimiter=",", ndmin=2)
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path}: not a box file ({exc})") from None


def overlaps(gt: np.ndarray, boxes: np.ndarray) -> tuple[float, ...]:
    rows = min(len(gt), len(boxes))
    gt, boxes = gt[1:rows], boxes[1:rows]
    gt_centre, centre = gt[:, :2] + gt[:, 2:] / 2, boxes[:, :2] + boxes[:, 2:] / 2
    first_size = np.repeat(gt[:1, 2:], len(gt), axis=0)

    def mean_iou(candidates: np.ndarray) -> float:
        return float(np.nanmean(iou(candidates, gt)))

    log_size_ratio = 0.5 * np.log((boxes[:, 2] * boxes[:, 3]) / (gt[:, 2] * gt[:, 3]))
    return (mean_iou(boxes),
            mean_iou(np.c_[gt_centre - boxes[:, 2:] / 2, boxes[:, 2:]]),
            mean_iou(np.c_[centre - gt[:, 2:] / 2, gt[:, 2:]]),
            mean_iou(np.c_[centre - first_size / 2, first_size]),
            float(np.nanmean(log_size_ratio)), float(np.nanmean(log_size_ratio[-10:])))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("boxes", type=Path, help="folder of NAME.txt box files (one tracker of an evaluation)")
    parser.add_argument("--dataset", type=Path, required=True, help="the sequence directories the boxes are of")
    args = parser.parse_args()
    files = sorted(p for p in args.boxes.glob("*.txt") if "_start" not in p.stem and not p.stem.endswith("_time"))
    if not files:
        raise SystemExit(f"{args.boxes}: no box files")
    rows = []
    print(f"{'sequence':26s} {'boxes':>7s} {'GT centre':>10s} {'GT size':>8s} {'1st size':>9s}"
          f" {'size bias':>10s} {'at the end':>11s}")
    for path in files:
        gt = load_boxes(args.dataset / path.stem / "groundtruth_rect.txt")
        rows.append(overlaps(gt, load_boxes(path)))
        print(f"{path.stem:26s} {_row(rows[-1])}")
    print(f"{'mean':26s} {_row(np.mean(rows, axis=0))}")
    return 0


def _row(values) -> str:
    overlaps_part = " ".join(f"{v:{w}.3f}" for v, w in zip(values[:4], (7, 10, 8, 9)))
    return overlaps_part + " ".join(f"{v:+{w}.3f}" for v, w in zip(values[4:], (11, 12)))


if __name__ == "__main__":
    sys.exit(main())
