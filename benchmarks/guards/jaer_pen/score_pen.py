"""Guard on a real sensor: the jAER DVS128 pen recording, where the pen leaves the view and comes back.

Tracks the pen with the shipped ``fast`` tracker from its first labelled row (``groundtruth.csv``
beside this file; README.md says how it was labelled) and prints the success score on the rows where
the pen is in view, then per stretch out of view the share of rows reported ``lost`` or ``uncertain``
and whether every box stayed on the sensor, and per return how many rows the box took to overlap the
pen again (IoU >= 0.1).

    python benchmarks/guards/jaer_pen/score_pen.py [--recording FILE] [--weights PT] [--tracker-set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_RECORDING = HERE.parents[3] / "shared" / "data" / "events" / "aedat2" / "jaer_dvs128_pen_short.aedat"


def read_labels(path: Path = HERE / "groundtruth.csv"):
    """``(t_us, boxes (N, 4) with NaN rows out of view, in_view (N,) bool)``."""
    table = np.genfromtxt(path, delimiter=",", names=True)
    boxes = np.stack([table[c] for c in "xywh"], axis=1)
    return table["t_us"].astype(np.int64), boxes, table["in_view"].astype(bool)


def track_pen(recording=DEFAULT_RECORDING, weights=None, **overrides):
    """``(boxes, in_view)`` from the first labelled row on: the tracker's :class:`TrackedBox` rows and the labels."""
    from siamevent.events.io import read_events
    from siamevent.tracking.siamevent_tracker import SiamEventTracker

    t_us, labels, in_view = read_labels()
    first = int(np.flatnonzero(in_view)[0])
    tracker = SiamEventTracker.from_pretrained("fast", weights, **overrides)
    rows = list(tracker.track(read_events(recording), labels[first], t_us[first:]))
    return [box for _, box, _ in rows], labels[first:], in_view[first:]


def stretches(mask: np.ndarray):
    """``(start, stop)`` of each run of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    return list(zip(edges[::2], edges[1::2]))


def main() -> int:
    from siamevent.evaluation.metrics import iou, sequence_curves
    from siamevent.tracking.confidence import visible_fraction
    from siamevent.tracking.config import parse_tracker_overrides

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--recording", type=Path, default=DEFAULT_RECORDING)
    parser.add_argument("--weights", type=Path, help="a fast checkpoint (default: the shipped weights)")
    parser.add_argument("--tracker-set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    boxes, labels, in_view = track_pen(args.recording, args.weights, **parse_tracker_overrides(args.tracker_set))
    first = len(read_labels()[0]) - len(boxes)  # rows are numbered as in groundtruth.csv
    plain = np.array([tuple(b) for b in boxes])
    print(f"success score, rows in view: {sequence_curves(plain, labels).success_score:.3f}")
    overlaps = iou(plain, np.where(in_view[:, None], labels, -1e6))
    for start, stop in stretches(~in_view):
        states = [boxes[k].state for k in range(start, stop)]
        on_sensor = min(visible_fraction(boxes[k], (128, 128)) for k in range(start, stop))
        doubtful = sum(s != "tracked" for s in states[1:]) / max(len(states) - 1, 1)
        print(f"out of view rows {first + start}-{first + stop - 1}: lost or uncertain {doubtful:.2f} of them after the first; "
              f"least share of a box on the sensor {on_sensor:.2f}")
        if stop < len(in_view):
            back = next((k - stop for k in range(stop, len(in_view)) if in_view[k] and overlaps[k] >= 0.1), None)
            print(f"  the pen is back at row {first + stop}: the box overlaps it {'never' if back is None else f'{back} row(s) later'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
