"""Does the template's motion direction matter? One-step localisation (``experiments/one_step.py``)
with the target edge initialisation swept along the target's own motion.

The paper's edge initialisation moves the virtual camera right, then down, so the template's
edges fire with the polarities of that motion, while a search window's events carry the
polarities of wherever the target moved. Per update this rebuilds the template from the first
frame with the sweep along the GT displacement of that interval (``oracle``, an upper bound
a tracker could approach with its own velocity estimate), or against it (``reverse``), and
scores the update from the previous GT box; intervals where the target moved less than
``--min-move`` pixels keep the paper's template in every variant.

    python experiments/direction_template.py --dataset /work/out/val_sim --weights src/siamevent/weights/fast/model.pt
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from siamevent.data.sequence import Sequence, is_sequence_dir
from siamevent.tracking.siamevent_tracker import SiamEventTracker
from one_step import scored_rows, scores

ANGLE_BINS = 16


def run(tracker: SiamEventTracker, sequence: Sequence, variant: str, min_move: float):
    gt, ts = sequence.groundtruth, sequence.timestamps_us
    stream = sequence.events()
    ts0 = int(ts[0])
    paper_events, paper_window = tracker.edge_init_template(sequence, sequence.init_box, ts0)
    cache = {}
    predicted, rows = [], scored_rows(sequence)
    moved, current = 0, None
    for k in rows:
        move = (gt[k, :2] + gt[k, 2:] / 2) - (gt[k - 1, :2] + gt[k - 1, 2:] / 2)
        if variant == "paper" or np.hypot(*move) < min_move:
            events, window = paper_events, paper_window
        else:
            moved += 1
            sign = 1.0 if variant == "oracle" else -1.0
            angle = round(math.atan2(move[1], move[0]) / (2 * math.pi) * ANGLE_BINS) % ANGLE_BINS
            if angle not in cache:
                theta = 2 * math.pi * angle / ANGLE_BINS
                cache[angle] = tracker.edge_init_template(sequence, sequence.init_box, ts0,
                                                          direction=(sign * math.cos(theta), sign * math.sin(theta)))
            events, window = cache[angle]
        if events is not current:  # embed a template only when the choice changes
            tracker.init(events, sequence.init_box, ts0, time_window=window)
            current = events
        tracker.place(gt[k - 1], int(ts[k - 1]))
        predicted.append(tracker.update(tracker.window(stream, int(ts[k - 1]), int(ts[k])), int(ts[k])))
    return (*scores(predicted, gt[rows]), moved / max(len(rows), 1))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--weights", required=True)
    parser.add_argument("--min-move", type=float, default=1.0, help="pixels (default 1)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    tracker = SiamEventTracker.from_pretrained("fast", weights=args.weights, num_threads=args.threads)
    paths = sorted(p for p in args.dataset.iterdir() if is_sequence_dir(p))
    print(f"{'variant':8s} {'sequence':24s} {'mean IoU':>9s} {'within':>7s} {'moved':>6s}")
    for variant in ("paper", "oracle", "reverse"):
        per_sequence = []
        for path in paths:
            per_sequence.append(run(tracker, Sequence(path), variant, args.min_move))
            print(f"{variant:8s} {path.name:24s} {per_sequence[-1][0]:9.3f} {per_sequence[-1][1]:7.3f} "
                  f"{per_sequence[-1][2]:6.2f}", flush=True)
        mean = np.mean(per_sequence, axis=0)
        print(f"{variant:8s} {'mean':24s} {mean[0]:9.3f} {mean[1]:7.3f} {mean[2]:6.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
