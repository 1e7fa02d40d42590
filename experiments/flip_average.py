"""Mirrored test-time averaging on a dataset: each response averaged with that of the left-right
mirrored template and search crops (flipped back), against the plain tracker.

Prints, per sequence and in the mean, full-tracking success and one-step mean IoU
(``experiments/one_step.py``), for the ``fast`` preset with the given weights. It costs two
network runs per update.

    python experiments/flip_average.py --dataset /work/out/val_sim --weights src/siamevent/weights/fast/model.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from siamevent.data.sequence import Sequence, is_sequence_dir
from siamevent.evaluation.metrics import evaluate_boxes
from siamevent.tracking.config import parse_tracker_overrides
from siamevent.tracking.siamevent_tracker import SiamEventTracker

sys.path.insert(0, str(Path(__file__).resolve().parent))
from one_step import one_step  # noqa: E402


class MirrorAveraged:
    """Branches whose response is the mean of the plain and the mirrored one."""

    def __init__(self, inner):
        self.inner = inner

    def template(self, z):
        return self.inner.template(z), self.inner.template(np.ascontiguousarray(z[..., ::-1]))

    def responses(self, features, x):
        plain = self.inner.responses(features[0], x)
        mirrored = self.inner.responses(features[1], np.ascontiguousarray(x[..., ::-1]))[..., ::-1]
        return 0.5 * (plain + mirrored)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--weights", default=None, help="checkpoint (default: the shipped fast weights)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="tracker option, e.g. window_influence=0.176 (repeatable)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    overrides = parse_tracker_overrides(args.overrides)
    paths = sorted(p for p in args.dataset.iterdir() if is_sequence_dir(p))
    for mirrored in (False, True):
        success, local = [], []
        for path in paths:
            sequence = Sequence(path)
            tracker = SiamEventTracker.from_pretrained("fast", weights=args.weights, num_threads=args.threads,
                                                       **overrides)
            if mirrored:
                tracker.locator.branches = MirrorAveraged(tracker.locator.branches)
            success.append(evaluate_boxes(tracker.track_sequence(sequence).boxes, sequence.groundtruth).success_score)
            local.append(one_step(tracker, sequence)[0])
            print(f"{'mirrored' if mirrored else 'plain':8s} {path.name:24s} success {success[-1]:.3f} "
                  f"one-step {local[-1]:.3f}", flush=True)
        print(f"{'mirrored' if mirrored else 'plain':8s} {'mean':24s} success {np.mean(success):.3f} "
              f"one-step {np.mean(local):.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
