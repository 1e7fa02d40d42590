"""Table IV: SiamEvent without target edge initialisation and without the edge detector.

    python experiments/table4_ablation.py --dataset DIR --out $OUT/table4 [--weights PATH]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from siamevent.evaluation.experiment import score_siamevent_variant
from siamevent.evaluation.report import overall_table
from siamevent.io_utils import atomic_write_text

VARIANTS = (("w/o initialization", {"edge_init": False}), ("w/o edge detector", {"edge_detector": False}),
            ("SiamEvent", {}))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--weights", default=None)
    parser.add_argument("--config", default="paper", help="tracker preset (default paper)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    rows, fps = {}, {}
    for k, (label, overrides) in enumerate(VARIANTS):
        options = {"config": args.config, **overrides}
        if args.weights:
            options["weights"] = args.weights
        scored = score_siamevent_variant(args.dataset, args.out / f"variant{k}", options, label,
                                         workers=args.workers)
        if scored is not None:
            rows[label], fps[label] = scored
    table = overall_table(rows, fps)
    print(table)
    atomic_write_text(args.out / "table4.md", "# Table IV: edge initialisation and edge detector\n\n" + table + "\n")
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
