"""Score variants of the siamevent tracker (weights and TrackerConfig overrides) on one dataset.

Each variant is a label and a mapping of ``siamevent`` tracker options: ``weights``,
``config`` (the preset, default ``fast``) and any ``TrackerConfig`` field. One
``siamevent evaluate`` run per variant goes to ``OUT/<label>/``, and one line per variant is printed.
``--tracker siamfc`` (or ``siamfc-blur8``, ``siamfc-blur16``) scores the SiamFC-on-frames baseline's
variants instead: ``weights``, ``config`` (its preset, default ``paper``) and ``TrackerConfig`` fields.

    python experiments/tracker_variants.py --dataset $OUT/shared_sim --out $OUT/variants \\
        '{"cap015": {"max_search_density": 0.15}, "gate": {"min_peak_logit": 0.0}}'
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from siamevent.evaluation.experiment import score_siamevent_variant
from siamevent.evaluation.protocol import OTB_TRE_SEGMENTS, Protocol


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("variants", help='JSON object {"label": {option: value, ...}, ...}')
    parser.add_argument("--dataset", required=True, help="directory of sequence directories")
    parser.add_argument("--out", type=Path, required=True, help="one result directory per variant goes here")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--protocol", choices=("ope", "tre"), default="ope", help="as siamevent evaluate's")
    parser.add_argument("--segments", type=int, default=OTB_TRE_SEGMENTS, help="TRE: parts per sequence")
    parser.add_argument("--tracker", choices=("siamevent", "siamfc", "siamfc-blur8", "siamfc-blur16"),
                        default="siamevent", help="the Siamese tracker whose variants these are (default siamevent)")
    args = parser.parse_args()
    try:
        variants = json.loads(args.variants)
    except json.JSONDecodeError as exc:
        parser.error(f"variants: not JSON: {exc}")
    if not isinstance(variants, dict) or not all(isinstance(v, dict) for v in variants.values()):
        parser.error('variants: expected {"label": {option: value, ...}, ...}')
    failed = 0
    for label, options in variants.items():
        scored = score_siamevent_variant(args.dataset, args.out / label, options, label, workers=args.workers,
                                         protocol=Protocol(args.protocol, args.segments), tracker=args.tracker)
        if scored is None:
            failed += 1
            continue
        scores, fps = scored
        print(f"{label} {options} success={scores.success_score:.3f} "
              f"prec={scores.precision_score:.3f} fps={fps:.1f}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
