"""Is one evaluation's tracker better than another's on the same sequences? Paired by sequence.

Reads two ``results.json`` files of ``siamevent evaluate`` (or of ``experiments/tracker_variants.py``,
one folder per variant), or two trackers of one file, and prints, per sequence, the success scores of A and B and their
difference, then the mean difference with its standard error over sequences and a 95 % interval
from resampling the sequences (paired bootstrap). An interval that holds 0 means these sequences
cannot tell the two apart.

    python experiments/paired_difference.py $OUT/tre4/rd6to10/results.json $OUT/tre4/s9/results.json
    python experiments/paired_difference.py OUT/results.json OUT/results.json --tracker siamevent --tracker-b siamfc
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def success_by_sequence(path: Path, tracker: str, one_pass: bool) -> dict[str, float]:
    try:
        entry = json.loads(path.read_text())["trackers"][tracker]
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path}: not a readable results.json ({exc})") from None
    except KeyError:
        raise SystemExit(f"{path}: holds no scores of tracker {tracker!r}") from None
    if one_pass and "ope" in entry:
        entry = entry["ope"]
    return {name: scores["success_score"] for name, scores in entry["sequences"].items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("a", type=Path, help="results.json of tracker A")
    parser.add_argument("b", type=Path, help="results.json of tracker B")
    parser.add_argument("--tracker", default="siamevent", help="tracker A's name in its file (default siamevent)")
    parser.add_argument("--tracker-b", default=None, help="tracker B's name in its file (default: --tracker); "
                        "A and B may then be one file")
    parser.add_argument("--ope", action="store_true", help="of a TRE evaluation, compare its runs from row 0 only")
    parser.add_argument("--resamples", type=int, default=10_000)
    args = parser.parse_args()
    a = success_by_sequence(args.a, args.tracker, args.ope)
    b = success_by_sequence(args.b, args.tracker_b or args.tracker, args.ope)
    names = [n for n in a if n in b]
    if len(names) < 2:
        raise SystemExit(f"the two files share {len(names)} sequence(s); a paired comparison needs at least 2")
    diff = np.array([a[n] - b[n] for n in names])
    width = max(len(n) for n in names)
    print(f"{'sequence'.ljust(width)}      A      B   A - B")
    for name, d in zip(names, diff):
        print(f"{name.ljust(width)}  {a[name]:.3f}  {b[name]:.3f}  {d:+.3f}")
    rng = np.random.default_rng(0)
    means = diff[rng.integers(0, len(diff), size=(args.resamples, len(diff)))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    standard_error = diff.std(ddof=1) / np.sqrt(len(diff))
    print(f"mean A {np.mean([a[n] for n in names]):.3f}, B {np.mean([b[n] for n in names]):.3f}; "
          f"A - B = {diff.mean():+.3f} (standard error {standard_error:.3f}; 95 % bootstrap interval "
          f"{low:+.3f} to {high:+.3f}; A higher on {int((diff > 0).sum())} of {len(diff)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
