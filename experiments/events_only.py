"""Track the events of sequences alone, as a user with an event file and an init box does.

Each sequence's ``events.h5`` is tracked by ``siamevent.pipelines.track_input`` (what
``siamevent track FILE --init x,y,w,h --timestamps TS`` runs) with the first GT box and
the GT timestamps: no frames, so no edge initialisation. Scored against the GT as
``siamevent evaluate`` scores (init row left out).

    python experiments/events_only.py --dataset $OUT/val_sim --out $OUT/events_only
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from siamevent.data.sequence import Sequence, is_sequence_dir, read_boxes
from siamevent.evaluation.metrics import evaluate_boxes, mean_curves, sequence_curves
from siamevent.pipelines import track_input
from siamevent.tracking.config import parse_tracker_overrides
from siamevent.tracking.siamevent_tracker import SiamEventTracker


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, required=True, help="folder of simulated sequence directories")
    parser.add_argument("--out", type=Path, required=True, help="folder for the box files")
    parser.add_argument("--weights", default=None, help="siamevent checkpoint (default: shipped weights)")
    parser.add_argument("--tracker-set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of the fast tracker's config (repeatable)")
    args = parser.parse_args()
    tracker = SiamEventTracker.from_pretrained("fast", weights=args.weights,
                                               **parse_tracker_overrides(args.tracker_set))
    args.out.mkdir(parents=True, exist_ok=True)
    curves = []
    for path in sorted(p for p in args.dataset.iterdir() if is_sequence_dir(p)):
        sequence = Sequence(path)
        stamps = args.out / f"{path.name}.timestamps.txt"
        np.savetxt(stamps, sequence.timestamps_us, fmt="%d")
        out = args.out / f"{path.name}.txt"
        summary = track_input(path / "events.h5", out, init_box=tuple(sequence.init_box), timestamps_path=stamps,
                              tracker=tracker)
        boxes = read_boxes(out)
        curves.append(sequence_curves(boxes, sequence.groundtruth))
        print(f"{path.name:22s} success {evaluate_boxes(boxes, sequence.groundtruth).success_score:.3f}  "
              f"template {summary.get('template', '?')}")
    print(f"{'mean':22s} success {mean_curves(curves).scores().success_score:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
