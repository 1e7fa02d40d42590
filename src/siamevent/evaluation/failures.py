"""Where a tracker loses its target, whether it finds it again, and whether its state said so.

Per sequence (one run from the first row):

* ``first_lost_row``: the first scored GT row whose IoU with the box is below :data:`LOST_IOU`
  (None when there is none);
* ``recovered``: whether, after that row, the box overlaps the target again (IoU >= :data:`LOST_IOU`)
  for :data:`RECOVERY_ROWS` scored rows in a row;
* ``lost_for_good_row``: the first row of the loss the box never recovers from (None when it ends
  on the target);
* ``lost_fraction``: the share of scored rows with IoU below :data:`LOST_IOU`.

Over a tracker's sequences, :func:`summarise` counts those lost for good within their first
:data:`EARLY_FRACTION` of rows, and measures how well the tracker's own
state and confidence predict a row with IoU below :data:`LOST_IOU`: the area under the
precision-recall curve (average precision, positives = rows below the IoU), pooled over all
scored rows, beside the share of positive rows (what a guess scores).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from siamevent.evaluation.metrics import iou, valid_rows
from siamevent.tracking.base import STATES

#: a box overlapping the GT less than this has lost the target
LOST_IOU = 0.1
#: scored rows in a row at or above LOST_IOU that count as finding the target again
RECOVERY_ROWS = 5
#: a loss in this leading share of a sequence's rows is an early loss
EARLY_FRACTION = 0.1


@dataclass(frozen=True)
class SequenceFailure:
    first_lost_row: int | None
    recovered: bool
    lost_fraction: float
    num_rows: int
    lost_for_good_row: int | None = None

    @property
    def lost_early(self) -> bool:
        """Lost within the first :data:`EARLY_FRACTION` of rows and never recovered."""
        return self.lost_for_good_row is not None and self.lost_for_good_row < EARLY_FRACTION * self.num_rows

    def to_dict(self) -> dict:
        return {**asdict(self), "lost_early": self.lost_early}


def sequence_failure(boxes, groundtruth, *, skip_first: bool = True) -> SequenceFailure:
    """The failure record of one run's ``boxes`` against ``groundtruth`` (both (N, 4), row-aligned)."""
    gt = np.asarray(groundtruth, dtype=np.float64)
    scored = np.flatnonzero(valid_rows(gt, skip_first))
    overlaps = iou(np.asarray(boxes, dtype=np.float64)[scored], gt[scored])
    lost = overlaps < LOST_IOU
    if not lost.any():
        return SequenceFailure(None, False, 0.0, len(gt))
    first = int(np.argmax(lost))
    # where each run of RECOVERY_ROWS rows on the target ends
    run, recoveries = 0, []
    for k, is_lost in enumerate(lost):
        run = 0 if is_lost else run + 1
        if run >= RECOVERY_ROWS:
            recoveries.append(k)
    recovered = bool(recoveries) and recoveries[-1] > first
    after = recoveries[-1] + 1 if recoveries else 0
    for_good = int(scored[after + int(np.argmax(lost[after:]))]) if lost[after:].any() else None
    return SequenceFailure(int(scored[first]), recovered, float(lost.mean()), len(gt), for_good)


def average_precision(scores, positives) -> float:
    """Area under the precision-recall curve of ``scores`` ranking ``positives`` first
    (sum over thresholds of precision x recall gained, ties taken together); NaN without positives."""
    scores, positives = np.asarray(scores, dtype=np.float64), np.asarray(positives, dtype=bool)
    if not positives.any():
        return float("nan")
    order = np.argsort(-scores, kind="stable")
    scores, positives = scores[order], positives[order]
    # the last index of each run of equal scores: a threshold admits a whole tie at once
    ends = np.flatnonzero(np.r_[scores[1:] != scores[:-1], True])
    true_positives = np.cumsum(positives)[ends]
    precision = true_positives / (ends + 1)
    recall_gain = np.diff(np.r_[0, true_positives]) / positives.sum()
    return float(np.sum(precision * recall_gain))


def loss_scores(boxes, groundtruth, confidence, states, *, skip_first: bool = True):
    """``(is_lost, 1 - confidence, state rank)`` of the scored rows of one run: the rows to predict and
    the two predictors (state rank 0 tracked, 1 uncertain, 2 lost)."""
    gt = np.asarray(groundtruth, dtype=np.float64)
    scored = valid_rows(gt, skip_first)
    is_lost = iou(np.asarray(boxes, dtype=np.float64)[scored], gt[scored]) < LOST_IOU
    doubt = 1.0 - np.asarray(confidence, dtype=np.float64)[scored]
    rank = np.array([STATES.index(s) for s in np.asarray(states, dtype=object)[scored]], dtype=np.float64)
    return is_lost, doubt, rank


def summarise(failures: dict[str, SequenceFailure], predictions=None) -> dict:
    """The summary of a tracker's per-sequence failures, and with ``predictions`` (a list of
    :func:`loss_scores` of its runs) how well its state and confidence predict the lost rows."""
    early = [name for name, f in failures.items() if f.lost_early]
    summary = {
        "lost_iou": LOST_IOU,
        "sequences": len(failures),
        "lost_early_never_recovered": len(early),
        "lost_early_sequences": early,
        "ever_lost": sum(f.first_lost_row is not None for f in failures.values()),
        "mean_lost_fraction": float(np.mean([f.lost_fraction for f in failures.values()])) if failures else 0.0,
    }
    if predictions:
        is_lost = np.concatenate([p[0] for p in predictions])
        doubt = np.concatenate([p[1] for p in predictions])
        rank = np.concatenate([p[2] for p in predictions])
        known = np.isfinite(doubt)
        summary["lost_rows_share"] = float(is_lost.mean()) if len(is_lost) else float("nan")
        summary["state_average_precision"] = average_precision(rank, is_lost)
        summary["confidence_average_precision"] = (average_precision(doubt[known], is_lost[known])
                                                   if known.all() and len(known) else float("nan"))
        summary["state_counts"] = {s: int((rank == k).sum()) for k, s in enumerate(STATES)}
    return summary


@dataclass(frozen=True)
class LossContext:
    """What the target looked like at the row a track was lost for good (the causes to tell apart)."""

    row: int
    #: the target's shorter GT side, in sensor pixels
    target_side_px: float
    #: the GT centre's move into this row, as a share of how far the search reaches (half the target
    #: region, per axis; the larger axis): above 1 the target left the search region
    motion_over_reach: float
    #: events in the GT box in the window into this row, per pixel of the box (the edge detector
    #: skips an update at 0.05 per pixel of the larger target region)
    target_events_per_px: float
    #: events in the tracker's box in the same window, per pixel of its box: well above the target's
    #: when the box sits on something else that moves (a distractor)
    box_events_per_px: float
    #: pixels the box moved over the rows after the loss (up to RECOVERY_ROWS): near 0 when it held
    box_moved_px: float


def loss_context(sequence, boxes, row: int) -> LossContext:
    """The :class:`LossContext` of ``boxes`` (one run from row 0 of ``sequence``) at GT row ``row``."""
    from siamevent.geometry import target_region_size

    gt, ts = sequence.groundtruth, sequence.timestamps_us
    boxes = np.asarray(boxes, dtype=np.float64)
    x, y, w, h = gt[row]
    previous = next((k for k in range(row - 1, -1, -1) if np.all(np.isfinite(gt[k]))), row)
    move = np.abs((gt[row, :2] + gt[row, 2:] / 2) - (gt[previous, :2] + gt[previous, 2:] / 2))
    reach = np.asarray(target_region_size(w, h)) / 2.0
    window = sequence.events().slice_time_right_closed(int(ts[max(row - 1, 0)]), int(ts[row]))

    def density(box) -> float:
        bx, by, bw, bh = box
        inside = (window.x >= bx) & (window.x < bx + bw) & (window.y >= by) & (window.y < by + bh)
        return float(inside.sum()) / max(bw * bh, 1.0)

    later = boxes[row: min(row + RECOVERY_ROWS, len(boxes) - 1) + 1]
    moved = np.linalg.norm((later[-1, :2] + later[-1, 2:] / 2) - (later[0, :2] + later[0, 2:] / 2))
    return LossContext(row, float(min(w, h)), float(np.max(move / reach)), density(gt[row]), density(boxes[row]),
                       float(moved))


def main(argv=None) -> int:
    """Print the failures of one tracker in an ``evaluate`` output, with each loss's context."""
    import argparse
    from pathlib import Path

    from siamevent.data.sequence import Dataset, read_boxes

    parser = argparse.ArgumentParser(prog="python -m siamevent.evaluation.failures", description=main.__doc__)
    parser.add_argument("results", type=Path, help="the --out folder of siamevent evaluate")
    parser.add_argument("--dataset", required=True, help="the dataset it evaluated")
    parser.add_argument("--tracker", default="siamevent")
    parser.add_argument("--sequences", default=None, help="A,B: only these (default: every one in the results)")
    args = parser.parse_args(argv)
    dataset = Dataset(args.dataset)
    names = args.sequences.split(",") if args.sequences else sorted(
        p.name[:-4] for p in (args.results / args.tracker).glob("*.txt") if p.stem in dataset.names)
    print(f"{'sequence':24s} first  good  rec  lost   side  motion  target/px  box/px  moved")
    for name in names:
        sequence = dataset[name]
        boxes = read_boxes(args.results / args.tracker / f"{name}.txt")
        failure = sequence_failure(boxes, sequence.groundtruth)
        line = (f"{name:24s} {_row(failure.first_lost_row)} {_row(failure.lost_for_good_row)} "
                f"{'yes' if failure.recovered else ' no'}  {failure.lost_fraction:4.2f}")
        row = failure.lost_for_good_row if failure.lost_for_good_row is not None else failure.first_lost_row
        if row is not None:
            c = loss_context(sequence, boxes, row)
            line += (f"  {c.target_side_px:5.1f}  {c.motion_over_reach:6.2f}  {c.target_events_per_px:9.3f}  "
                     f"{c.box_events_per_px:6.3f}  {c.box_moved_px:5.1f}")
        print(line + ("  early" if failure.lost_early else ""))
    return 0


def _row(row) -> str:
    return f"{row:5d}" if row is not None else "    -"


if __name__ == "__main__":
    raise SystemExit(main())
