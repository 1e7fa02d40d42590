"""Table I analogue: SiamFC on clean / 8-merged / 16-merged frames, Mitrokhin and SiamEvent on events.

Runs on every dataset given (e.g. the sequences simulated from ../shared/data/frames and a
generated test set); each must hold frames/, blur_8/, blur_16/ for the siamfc rows.

    python experiments/table1.py --datasets $OUT/shared_sim --out $OUT/table1
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from siamevent.evaluation.experiment import run_experiment
from siamevent.evaluation.report import overall_table
from siamevent.io_utils import atomic_write_text

ROWS = "siamfc,siamfc-blur8,siamfc-blur16,mitrokhin,csrt,kcf,csrt-frames,siamevent"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--datasets", required=True, help="comma-separated dataset directories")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--trackers", default=ROWS)
    parser.add_argument("--weights", default=None, help="siamevent checkpoint")
    parser.add_argument("--siamfc-weights", default=None, help="frames checkpoint for the siamfc rows")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    options = {}
    if args.weights:
        options["siamevent"] = {"weights": args.weights}
    if args.siamfc_weights:
        options.update({n: {"weights": args.siamfc_weights} for n in ("siamfc", "siamfc-blur8", "siamfc-blur16")})
    sections = ["# Table I analogue", ""]
    for dataset in args.datasets.split(","):
        name = Path(dataset).name
        result = run_experiment(dataset, args.trackers.split(","), args.out / name, workers=args.workers,
                                tracker_options=options, progress=sys.stderr.isatty(),
                                on_failure=lambda t, msg: print(f"{t} failed: {msg}", file=sys.stderr))
        table = overall_table({n: s.overall.scores() for n, s in result.trackers.items()}, result.total_fps)
        print(f"{name}:\n{table}\n")
        sections += [f"## {name}", "", table, ""]
    atomic_write_text(args.out / "table1.md", "\n".join(sections))
    return 0


if __name__ == "__main__":
    sys.exit(main())
