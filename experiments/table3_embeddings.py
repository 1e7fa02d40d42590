"""Table III: the embedding ablation. One SiamEvent checkpoint per embedding under WEIGHTS_DIR:

    WEIGHTS_DIR/{count1,count2,voxel2,est}/model.pt

    python experiments/table3_embeddings.py --dataset DIR --weights-dir WEIGHTS_DIR --out $OUT/table3
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from siamevent.evaluation.experiment import score_siamevent_variant
from siamevent.evaluation.report import overall_table
from siamevent.io_utils import atomic_write_text

EMBEDDINGS = (("count1", "One-channel image"), ("count2", "Two-channel image"),
              ("voxel2", "Two-channel voxel"), ("est", "EST"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--weights-dir", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    rows, fps = {}, {}
    for key, label in EMBEDDINGS:
        weights = args.weights_dir / key / "model.pt"
        if not weights.is_file():
            print(f"{label}: no checkpoint at {weights}; row skipped", file=sys.stderr)
            continue
        scored = score_siamevent_variant(args.dataset, args.out / key, {"weights": str(weights)}, label,
                                         workers=args.workers)
        if scored is not None:
            rows[label], fps[label] = scored
    table = overall_table(rows, fps)
    print(table)
    atomic_write_text(args.out / "table3.md", "# Table III: embedding ablation\n\n" + table + "\n")
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
