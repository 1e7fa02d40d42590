"""The floor a tracker must clear: the init box kept for every row, scored as ``siamevent evaluate`` scores.

    python experiments/still_box.py --dataset $OUT/val_sim
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from siamevent.data.sequence import Sequence, is_sequence_dir
from siamevent.evaluation.metrics import evaluate_boxes, mean_curves, sequence_curves


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, required=True, help="folder of sequence directories")
    args = parser.parse_args()
    curves = []
    for path in sorted(p for p in args.dataset.iterdir() if is_sequence_dir(p)):
        gt = Sequence(path).groundtruth
        still = np.repeat(gt[:1], len(gt), axis=0)
        curves.append(sequence_curves(still, gt))
        print(f"{path.name:28s} success {evaluate_boxes(still, gt).success_score:.3f}")
    print(f"{'mean':28s} success {mean_curves(curves).scores().success_score:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
