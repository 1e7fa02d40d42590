"""Tracking metrics with OTB / got10k-toolkit semantics, plus the SiamEvent paper's scores.

All functions take ``(N, 4)`` arrays of ``x, y, w, h`` boxes (0-based, top-left).

* ``success`` curve: fraction of frames with IoU **strictly greater** than each of the
  21 thresholds ``linspace(0, 1, 21)``; success score = the curve's mean (got10k
  ``ExperimentOTB``); success rate = fraction with IoU > 0.5 (the curve at 0.5).
* ``precision`` curve: fraction of frames whose centre error is **at most** each of
  the thresholds ``0..50`` px; precision@20 = the curve at 20 px.
* normalised precision (LaSOT): centre error divided by the GT width / height per
  axis, thresholds ``linspace(0, 0.5, 51)``, score = the curve's mean (AUC).
* paper precision score (SiamEvent Sec. V-A, "threshold from 0 to 1, area under the
  precision curve"): centre error divided by the GT box diagonal, thresholds
  ``linspace(0, 1, 51)``, score = the curve's mean. The paper does not say what the
  error is normalised by; the diagonal keeps the threshold in [0, 1] meaningful for
  any aspect ratio (an error of one diagonal puts the centres a full box apart).

Rows whose GT is NaN (target out of view) are skipped. A predicted box that is NaN
or has no area counts as a failure (IoU 0, infinite centre error). The first row is
the init box handed to the tracker; ``skip_first=True`` (the default, as got10k does
for GOT-10k) leaves it out, ``skip_first=False`` keeps it (got10k's OTB experiment).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from siamevent.errors import SiamEventError

SUCCESS_THRESHOLDS = np.linspace(0.0, 1.0, 21)
PRECISION_THRESHOLDS_PX = np.arange(0, 51)
PRECISION_AT_PX = 20
NORMALIZED_PRECISION_THRESHOLDS = np.linspace(0.0, 0.5, 51)
PAPER_PRECISION_THRESHOLDS = np.linspace(0.0, 1.0, 51)
SUCCESS_RATE_IOU = 0.5
#: what scoring does with a result's first row (the init box): ``skip`` leaves it out (the
#: default; got10k's GOT-10k experiment), ``keep`` scores it as written, ``gt`` scores it
#: replaced by the GT box (got10k's ``ExperimentOTB.report``: ``boxes[0] = anno[0]``)
FIRST_ROW_RULES = ("skip", "keep", "gt")


def _as_boxes(boxes, name: str) -> np.ndarray:
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.ndim == 1 and arr.size == 4:
        arr = arr.reshape(1, 4)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise SiamEventError(f"{name} must be an (N, 4) array of x,y,w,h boxes, got shape {arr.shape}")
    return arr


def _check_pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    a, b = _as_boxes(a, "predicted boxes"), _as_boxes(b, "ground-truth boxes")
    if len(a) != len(b):
        raise SiamEventError(f"{len(a)} predicted boxes but {len(b)} ground-truth boxes; they must match row by row")
    return a, b


def iou(a, b) -> np.ndarray:
    """got10k ``rect_iou``: intersection over union with w, h as given (no +1), clipped to [0, 1].

    A row with a NaN box gets IoU 0.
    """
    a, b = _check_pair(a, b)
    x0 = np.maximum(a[:, 0], b[:, 0])
    y0 = np.maximum(a[:, 1], b[:, 1])
    x1 = np.minimum(a[:, 0] + a[:, 2], b[:, 0] + b[:, 2])
    y1 = np.minimum(a[:, 1] + a[:, 3], b[:, 1] + b[:, 3])
    inter = np.maximum(x1 - x0, 0.0) * np.maximum(y1 - y0, 0.0)
    union = a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.clip(inter / (union + np.finfo(float).eps), 0.0, 1.0)
    return np.where(np.isfinite(out), out, 0.0)


def centers(boxes) -> np.ndarray:
    boxes = _as_boxes(boxes, "boxes")
    return boxes[:, :2] + boxes[:, 2:] / 2.0


def center_error(a, b) -> np.ndarray:
    """Euclidean distance in pixels between box centres ``x + w/2, y + h/2``; NaN boxes give inf."""
    a, b = _check_pair(a, b)
    out = np.linalg.norm(centers(a) - centers(b), axis=1)
    return np.where(np.isfinite(out), out, np.inf)


def normalized_center_error(pred, gt) -> np.ndarray:
    """LaSOT: centre offset divided per axis by the GT width and height, then its length."""
    pred, gt = _check_pair(pred, gt)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.linalg.norm((centers(pred) - centers(gt)) / gt[:, 2:], axis=1)
    return np.where(np.isfinite(out), out, np.inf)


def diagonal_center_error(pred, gt) -> np.ndarray:
    """Centre error divided by the GT box diagonal (the paper-precision normalisation)."""
    pred, gt = _check_pair(pred, gt)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = center_error(pred, gt) / np.hypot(gt[:, 2], gt[:, 3])
    return np.where(np.isfinite(out), out, np.inf)


def success_curve(ious, thresholds=SUCCESS_THRESHOLDS) -> np.ndarray:
    """Fraction of rows with IoU > each threshold (strict, as got10k)."""
    ious = np.asarray(ious, dtype=np.float64)
    if ious.size == 0:
        return np.zeros(len(thresholds))
    return np.mean(ious[:, None] > np.asarray(thresholds)[None, :], axis=0)


def precision_curve(errors, thresholds=PRECISION_THRESHOLDS_PX) -> np.ndarray:
    """Fraction of rows with error <= each threshold."""
    errors = np.asarray(errors, dtype=np.float64)
    if errors.size == 0:
        return np.zeros(len(thresholds))
    return np.mean(errors[:, None] <= np.asarray(thresholds)[None, :], axis=0)


def valid_rows(gt, skip_first: bool = True) -> np.ndarray:
    """Boolean mask of the rows that count: finite GT with positive area, first row optional."""
    gt = _as_boxes(gt, "ground-truth boxes")
    mask = np.all(np.isfinite(gt), axis=1) & (gt[:, 2] > 0) & (gt[:, 3] > 0)
    if skip_first and len(mask):
        mask[0] = False
    return mask


@dataclass
class Curves:
    """The four curves of one sequence (or their mean over sequences)."""

    success: np.ndarray
    precision: np.ndarray
    normalized_precision: np.ndarray
    paper_precision: np.ndarray
    num_frames: int

    @property
    def success_score(self) -> float:
        return float(np.mean(self.success))

    @property
    def success_rate(self) -> float:
        return float(self.success[int(np.flatnonzero(np.isclose(SUCCESS_THRESHOLDS, SUCCESS_RATE_IOU))[0])])

    @property
    def precision_at_20(self) -> float:
        return float(self.precision[PRECISION_AT_PX])

    @property
    def normalized_precision_score(self) -> float:
        return float(np.mean(self.normalized_precision))

    @property
    def precision_score(self) -> float:
        return float(np.mean(self.paper_precision))

    def scores(self) -> "Scores":
        return Scores(
            success_score=self.success_score,
            precision_score=self.precision_score,
            success_rate=self.success_rate,
            precision_20=self.precision_at_20,
            normalized_precision=self.normalized_precision_score,
            num_frames=self.num_frames,
        )


@dataclass(frozen=True)
class Scores:
    success_score: float
    precision_score: float
    success_rate: float
    precision_20: float
    normalized_precision: float
    num_frames: int

    def to_dict(self) -> dict:
        return asdict(self)


def apply_first_row(pred, gt, rule: str) -> np.ndarray:
    """``pred`` as ``rule`` (:data:`FIRST_ROW_RULES`) scores it; score it with ``skip_first=(rule == "skip")``."""
    if rule not in FIRST_ROW_RULES:
        raise SiamEventError(f"first-row rule {rule!r}: choose from {list(FIRST_ROW_RULES)}")
    pred, gt = _check_pair(pred, gt)
    if rule == "gt" and len(pred):
        pred = pred.copy()
        pred[0] = gt[0]
    return pred


def sequence_curves(pred, gt, *, skip_first: bool = True) -> Curves:
    """Curves of one sequence; rows with NaN GT (and the init row if ``skip_first``) are dropped."""
    pred, gt = _check_pair(pred, gt)
    mask = valid_rows(gt, skip_first)
    pred, gt = pred[mask], gt[mask]
    return Curves(
        success=success_curve(iou(pred, gt)),
        precision=precision_curve(center_error(pred, gt)),
        normalized_precision=precision_curve(normalized_center_error(pred, gt), NORMALIZED_PRECISION_THRESHOLDS),
        paper_precision=precision_curve(diagonal_center_error(pred, gt), PAPER_PRECISION_THRESHOLDS),
        num_frames=int(mask.sum()),
    )


def pooled_curves(runs, *, skip_first: bool = True) -> Curves:
    """Curves of several runs on one sequence (TRE's segments), their rows pooled.

    ``runs`` is a list of ``(pred, gt)``, each run's first row being its init box, which
    ``skip_first`` leaves out of every run.
    """
    kept_pred, kept_gt = [], []
    for pred, gt in runs:
        pred, gt = _check_pair(pred, gt)
        mask = valid_rows(gt, skip_first)
        kept_pred.append(pred[mask])
        kept_gt.append(gt[mask])
    return sequence_curves(np.concatenate(kept_pred), np.concatenate(kept_gt), skip_first=False)


def mean_curves(curves: list[Curves]) -> Curves:
    """got10k averages per-sequence curves, so every sequence weighs the same whatever its length.

    Sequences with no valid row are left out (they have no curve to average).
    """
    kept = [c for c in curves if c.num_frames > 0]
    if not kept:
        raise SiamEventError("no sequence has a valid (non-NaN, non-init) ground-truth row to score")
    return Curves(
        success=np.mean([c.success for c in kept], axis=0),
        precision=np.mean([c.precision for c in kept], axis=0),
        normalized_precision=np.mean([c.normalized_precision for c in kept], axis=0),
        paper_precision=np.mean([c.paper_precision for c in kept], axis=0),
        num_frames=int(sum(c.num_frames for c in kept)),
    )


def evaluate_boxes(pred, gt, *, skip_first: bool = True) -> Scores:
    """All scores of one sequence."""
    return sequence_curves(pred, gt, skip_first=skip_first).scores()
