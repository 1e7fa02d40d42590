"""One Table I from several ``siamevent evaluate`` runs: overall scores and per-sequence success.

Each argument names a row and where it comes from, ``LABEL=OUT_DIR/results.json:TRACKER``
(``:TRACKER`` may be left out when the run scored one tracker only). Rows keep the given
order; the per-sequence columns are the sequences of the first row.

    python experiments/merge_results.py "SiamEvent (real)=$OUT/eval/val_real/results.json:siamevent" \\
        "SiamFC (real)=$OUT/eval/val_real/results.json:siamfc" ...
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def load_row(spec: str) -> tuple[str, dict]:
    label, _, source = spec.partition("=")
    stem, sep, tracker = source.partition(".json:")
    path = stem + ".json" if sep else source
    results = json.loads(Path(path).read_text())["trackers"]
    if not tracker:
        if len(results) != 1:
            raise SystemExit(f"{path}: holds {sorted(results)}; name one as {path}:TRACKER")
        tracker = next(iter(results))
    if tracker not in results:
        raise SystemExit(f"{path}: no tracker {tracker!r}; it holds {sorted(results)}")
    return label, results[tracker]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rows", nargs="+", metavar="LABEL=RESULTS.json[:TRACKER]")
    args = parser.parse_args()
    rows = [load_row(spec) for spec in args.rows]
    print("| Tracker | Success score | Precision score | Success rate | FPS |")
    print("|---|---|---|---|---|")
    for label, result in rows:
        overall = result["overall"]
        print(f"| {label} | {overall['success_score']:.3f} | {overall['precision_score']:.3f} | "
              f"{overall['success_rate']:.3f} | {overall['fps']:.1f} |")
    names = list(rows[0][1]["sequences"])
    print("\nSuccess score per sequence:\n")
    print("| Tracker | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for label, result in rows:
        cells = [f"{result['sequences'][n]['success_score']:.3f}" if n in result["sequences"] else "–"
                 for n in names]
        print(f"| {label} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
