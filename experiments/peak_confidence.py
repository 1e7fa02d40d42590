"""Does the response peak tell a tracked target from a lost one? (the peak gate, ``min_peak_logit``)

Tracks each sequence of a dataset once from its first box (OPE) with the ``siamevent``
tracker, records the winning peak logit of every located update beside the IoU of the box
it produced with the ground truth, and prints per sequence and overall: the share of updates
that are lost (IoU 0), the peak's quartiles for tracked and for lost updates, and, per
candidate gate, the share of each that a gate at that logit would hold.

    python experiments/peak_confidence.py --dataset /work/out/val_sim --gates -2 -1 0 1
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from siamevent.data.sequence import Dataset
from siamevent.evaluation.metrics import iou, valid_rows
from siamevent.tracking.siamevent_tracker import SiamEventTracker


def peaks_and_overlaps(tracker: SiamEventTracker, sequence) -> tuple[np.ndarray, np.ndarray]:
    """``(peak logit, IoU)`` of each located update of one OPE run of ``sequence``."""
    located: dict[int, float] = {}
    locate = tracker.locator.locate

    def recording(*args, **kwargs):
        location = locate(*args, **kwargs)
        located[tracker._t_last] = location.peak_score
        return location

    tracker.locator.locate = recording
    result = tracker.track_sequence(sequence)
    row_of = {int(t): k for k, t in enumerate(sequence.timestamps_us)}
    rows = np.array([row_of[t_us] for t_us in located], dtype=int)
    peaks = np.fromiter(located.values(), dtype=np.float64, count=len(located))
    counted = valid_rows(sequence.groundtruth)[rows]
    return peaks[counted], iou(result.boxes, sequence.groundtruth)[rows[counted]]


def quartiles(values: np.ndarray) -> str:
    return " ".join(f"{q:+.2f}" for q in np.quantile(values, (0.25, 0.5, 0.75))) if len(values) else "-"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--weights", default=None, help="default: the shipped fast weights")
    parser.add_argument("--tracker", default="{}", help="JSON TrackerConfig overrides of the fast preset")
    parser.add_argument("--gates", type=float, nargs="+", default=[-2.0, -1.0, 0.0, 1.0])
    args = parser.parse_args()
    overrides = json.loads(args.tracker)
    all_peaks, all_overlaps = [], []
    print(f"{'sequence':28s} {'updates':>7s} {'lost':>5s}  peak quartiles: tracked | lost")
    for sequence in Dataset(args.dataset):
        tracker = SiamEventTracker.from_pretrained("fast", weights=args.weights, num_threads=1, **overrides)
        peaks, overlaps = peaks_and_overlaps(tracker, sequence)
        lost = overlaps == 0
        print(f"{sequence.path.name:28s} {len(peaks):7d} {lost.mean():5.2f}  "
              f"{quartiles(peaks[~lost])} | {quartiles(peaks[lost])}", flush=True)
        all_peaks.append(peaks)
        all_overlaps.append(overlaps)
    peaks, overlaps = np.concatenate(all_peaks), np.concatenate(all_overlaps)
    lost = overlaps == 0
    print(f"{'all':28s} {len(peaks):7d} {lost.mean():5.2f}  {quartiles(peaks[~lost])} | {quartiles(peaks[lost])}")
    for gate in args.gates:
        held = peaks < gate
        print(f"gate {gate:+.1f}: holds {held[~lost].mean():.2f} of tracked updates and "
              f"{held[lost].mean() if lost.any() else float('nan'):.2f} of lost ones")
    return 0


if __name__ == "__main__":
    sys.exit(main())
