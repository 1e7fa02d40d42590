"""Speed analysis: updates per second of each tracker on one dataset, single process, one thread.

FPS = updates / summed update compute (the init call excluded), as in results.json.
Run every tracker in the same process so the ratios are comparable on a noisy machine.

    python experiments/speed.py --dataset DIR --out /tmp/speed [--trackers mitrokhin,csrt,kcf]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from siamevent.evaluation.experiment import run_experiment
from siamevent.io_utils import atomic_write_text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--trackers", default="siamevent,mitrokhin,csrt,kcf")
    parser.add_argument("--weights", default=None)
    args = parser.parse_args()
    options = {"siamevent": {"weights": args.weights}} if args.weights else {}
    result = run_experiment(args.dataset, args.trackers.split(","), args.out / "results", workers=1,
                            tracker_options=options, progress=sys.stderr.isatty(),
                            on_failure=lambda t, msg: print(f"{t} failed: {msg}", file=sys.stderr))
    lines = ["| Tracker | FPS (updates / compute s) |", "|---|---|"]
    lines += [f"| {name} | {fps:.1f} |" for name, fps in result.total_fps.items() if name in result.trackers]
    table = "\n".join(lines)
    print(table)
    atomic_write_text(args.out / "speed.md", "# Speed\n\n" + table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
