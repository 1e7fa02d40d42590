"""Evaluation: OTB/got10k metrics, the tracker registry, experiments, streaming evaluation, plots."""

from siamevent.evaluation.metrics import (
    Scores,
    center_error,
    evaluate_boxes,
    iou,
    precision_curve,
    sequence_curves,
    success_curve,
)

__all__ = ["Scores", "center_error", "evaluate_boxes", "iou", "precision_curve", "sequence_curves", "success_curve"]
