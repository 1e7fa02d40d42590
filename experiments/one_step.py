"""One-step localisation on a dataset: before every update the tracker is put back on the
previous GT box, so each update is scored on its own, without the drift of the updates before.

Full tracking success on 8 `val` videos moves by ±0.04 between neighbouring checkpoints of one
run, because one lost target costs the rest of its video. Here a network's local
discriminability is measured on every GT interval of every video (the template stays the
one the tracker took at the first row, as in tracking), which is far less noisy. Per
network and sequence it prints the mean IoU of the update's box with the GT box and the
share of updates whose centre error is under half the target's size (sqrt(w h) / 2), and,
first, the same for the previous GT box itself (a tracker that never moves).

``--horizon H`` puts the tracker back on the GT box every H rows only, so drift over up to H
updates counts, while a lost target costs at most H - 1 rows; the floor is then the GT box of
the last restart, kept.

    python experiments/one_step.py --dataset $OUT/val_sim --weights shipped=src/siamevent/weights/fast/model.pt other=runs/x/best.pt \
        --siamfc "SiamFC frames=src/siamevent/weights/siamfc/model.pt"

``--siamfc`` scores SiamFC on the clean frames the same way (the frame of each GT row), with the
same tracker preset.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from siamevent.baselines.siamfc_frames import SiamFCFrameTracker
from siamevent.data.sequence import Sequence, is_sequence_dir
from siamevent.evaluation.metrics import center_error, iou
from siamevent.tracking.config import parse_tracker_overrides
from siamevent.tracking.siamevent_tracker import SiamEventTracker


def scored_rows(sequence: Sequence) -> list[int]:
    """The GT rows k whose box and the previous row's box are both known."""
    gt = sequence.groundtruth
    known = np.isfinite(gt).all(axis=1) & (gt[:, 2] > 0) & (gt[:, 3] > 0)
    return [k for k in range(1, len(gt)) if known[k - 1] and known[k]]


def restarts(rows: list[int], horizon: int):
    """``(k, restart)`` per scored row: restart (from the previous GT box) every ``horizon`` rows,
    and after a gap in the scored rows."""
    previous = None
    for i, k in enumerate(rows):
        yield k, i % horizon == 0 or previous != k - 1
        previous = k


def scores(predicted, truth) -> tuple[float, float]:
    """``(mean IoU, share of centre errors within half the target size)``."""
    predicted, truth = np.asarray(predicted, float), np.asarray(truth, float)
    half_size = 0.5 * np.sqrt(truth[:, 2] * truth[:, 3])
    return float(iou(predicted, truth).mean()), float((center_error(predicted, truth) <= half_size).mean())


def one_step(tracker: SiamEventTracker | None, sequence: Sequence, horizon: int = 1) -> tuple[float, float]:
    """The scores of ``tracker``'s updates, each from the previous GT box; None: that box itself
    (with a horizon, the GT box of the last restart).

    With ``horizon`` H > 1 the tracker is put back on the GT box every H rows only, and follows
    its own boxes in between: every update is scored at most H - 1 updates after a restart."""
    gt, ts = sequence.groundtruth, sequence.timestamps_us
    rows = scored_rows(sequence)
    if tracker is None:  # the GT box of the last restart, kept
        kept, start = [], None
        for k, restart in restarts(rows, horizon):
            start = k - 1 if restart else start
            kept.append(start)
        return scores(gt[kept], gt[rows])
    stream = sequence.events()
    tracker.init_sequence(sequence, stream, sequence.init_box, int(ts[0]))
    predicted = []
    for k, restart in restarts(rows, horizon):
        if restart:
            tracker.place(gt[k - 1], int(ts[k - 1]))
        predicted.append(tracker.update(tracker.window(stream, int(ts[k - 1]), int(ts[k])), int(ts[k])))
    return scores(predicted, gt[rows])


def one_step_frames(tracker: SiamFCFrameTracker, sequence: Sequence, horizon: int = 1) -> tuple[float, float]:
    """:func:`one_step` for SiamFC on the sequence's clean frames."""
    import cv2

    gt, frames = sequence.groundtruth, sequence.frame_paths()
    rows = scored_rows(sequence)
    tracker.init_frame(cv2.imread(str(frames[0]), cv2.IMREAD_COLOR), sequence.init_box)
    predicted = []
    for k, restart in restarts(rows, horizon):
        if restart:
            tracker.place(gt[k - 1])
        predicted.append(tracker.update_frame(cv2.imread(str(frames[k]), cv2.IMREAD_COLOR)))
    return scores(predicted, gt[rows])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, required=True, help="folder of sequence directories")
    parser.add_argument("--weights", nargs="*", default=[], metavar="LABEL=PATH")
    parser.add_argument("--siamfc", nargs="*", default=[], metavar="LABEL=PATH", help="SiamFC frames networks")
    parser.add_argument("--tracker", default="fast", help="tracker preset (default fast)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="tracker option for every network, e.g. window_mode=duration (repeatable)")
    parser.add_argument("--horizon", type=int, default=1,
                        help="put the tracker back on the GT box every H rows only (default 1: every update)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    overrides = parse_tracker_overrides(args.overrides)
    paths = sorted(p for p in args.dataset.iterdir() if is_sequence_dir(p))
    print(f"{'network':24s} {'sequence':24s} {'mean IoU':>9s} {'within':>7s}")
    runs = [("previous GT box", None, one_step)]
    runs += [(label, SiamEventTracker.from_pretrained(args.tracker, weights=weights, num_threads=args.threads,
                                                             **overrides),
              one_step) for label, _, weights in (item.partition("=") for item in args.weights)]
    runs += [(label, SiamFCFrameTracker(weights=weights, config=args.tracker, **overrides), one_step_frames)
             for label, _, weights in (item.partition("=") for item in args.siamfc)]
    for label, tracker, score in runs:
        per_sequence = []
        for path in paths:
            per_sequence.append(score(tracker, Sequence(path), args.horizon))
            print(f"{label:24s} {path.name:24s} {per_sequence[-1][0]:9.3f} {per_sequence[-1][1]:7.3f}", flush=True)
        mean_iou, within = np.mean(per_sequence, axis=0)
        print(f"{label:24s} {'mean':24s} {mean_iou:9.3f} {within:7.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
