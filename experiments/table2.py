"""Table II analogue: the real RPG clip, five annotated objects, one column per object.

    python experiments/table2.py --out $OUT/table2 [--trackers mitrokhin,csrt,kcf] [--weights PATH]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from siamevent.data.rpg import build_rpg_dataset
from siamevent.evaluation.experiment import run_experiment
from siamevent.evaluation.report import per_sequence_table
from siamevent.io_utils import atomic_write_text
from siamevent.tracking.config import parse_tracker_overrides

DEFAULT_RECORDING = Path(__file__).resolve().parents[2] / "shared" / "data" / "events" / "rpg_dynamic_translation_0.49s"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--recording", type=Path, default=DEFAULT_RECORDING)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--trackers", default="siamevent,mitrokhin,csrt,kcf")
    parser.add_argument("--weights", default=None, help="siamevent checkpoint (default: shipped weights)")
    parser.add_argument("--tracker-set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of the siamevent tracker's config (repeatable)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    dataset = build_rpg_dataset(args.recording, args.out / "dataset", overwrite=True)
    siamevent = parse_tracker_overrides(args.tracker_set)
    if args.weights:
        siamevent["weights"] = args.weights
    options = {"siamevent": siamevent} if siamevent else {}
    result = run_experiment(dataset.path, args.trackers.split(","), args.out / "results", workers=args.workers,
                            tracker_options=options, progress=sys.stderr.isatty(),
                            on_failure=lambda name, msg: print(f"{name} failed: {msg}", file=sys.stderr))
    per = {n: ({q: c.scores() for q, c in s.sequences.items()}, s.overall.scores()) for n, s in result.trackers.items()}
    table = per_sequence_table(per, dataset.names)
    print(table)
    atomic_write_text(args.out / "table2.md", "# Table II analogue (RPG dynamic_translation, 0.49 s)\n\n" + table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
