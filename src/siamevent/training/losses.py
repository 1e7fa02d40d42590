"""The logistic loss on the response map, balanced between positives and negatives.

Labels (paper Eq. 4): 1 for cells within ``radius`` (Euclidean, in response
cells; the paper's R = 3) of the map centre, 0 elsewhere. siamfc-pytorch uses
an L1 radius of 2 cells; we follow the paper. With ``sigma`` > 0 the labels are
soft instead, exp(-d^2 / (2 sigma^2)) at distance d, so a peak one cell off costs
more than one on the centre (the disc labels every cell inside it alike).

Loss (paper Eq. 5): the logistic loss log(1 + exp(-P L)) with L in {-1, +1},
which is exactly ``binary_cross_entropy_with_logits`` with labels in {0, 1}.

Balancing (siamfc-pytorch's ``BalancedLoss``): a 17x17 map with R = 3 has 29
positives and 260 negatives, so a plain mean is dominated by negatives. Each
positive cell gets weight 1/(2 * #positives) and each negative 1/(2 * #negatives),
counted over the whole batch: positives and negatives contribute half the loss
each, and the result is a weighted mean (a constant 0 predictor scores log 2).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

_label_cache: dict[tuple[int, float, float], torch.Tensor] = {}


def response_labels(size: int, radius: float, sigma: float = 0.0) -> torch.Tensor:
    """``(size, size)`` float32 map: 1 within ``radius`` cells of the centre, else 0; with
    ``sigma`` > 0, exp(-d^2 / (2 sigma^2)) at distance d cells instead."""
    key = (int(size), float(radius), float(sigma))
    if key not in _label_cache:
        coords = torch.arange(size, dtype=torch.float32) - (size - 1) / 2.0
        squared = coords[:, None] ** 2 + coords[None, :] ** 2
        if sigma > 0:
            _label_cache[key] = torch.exp(-squared / (2.0 * sigma * sigma))
        else:
            _label_cache[key] = (squared <= radius * radius).to(torch.float32)
    return _label_cache[key]


def balanced_weights(labels: torch.Tensor) -> torch.Tensor:
    """Weights summing to 1: half over the positives, half over the negatives."""
    positive = labels > 0.5
    num_pos = positive.sum().clamp(min=1).to(labels.dtype)
    num_neg = (~positive).sum().clamp(min=1).to(labels.dtype)
    weights = torch.where(positive, 0.5 / num_pos, 0.5 / num_neg)
    return weights / weights.sum()


def balanced_logistic_loss(responses: torch.Tensor, radius: float = 3.0, negatives=None,
                           sigma: float = 0.0) -> torch.Tensor:
    """Loss of responses ``(B, 1, R, R)`` whose target sits at the centre of every map, except the
    samples flagged in ``negatives`` (negative pairs), whose every cell is background; ``sigma``
    > 0 makes the labels soft (:func:`response_labels`)."""
    labels = response_labels(responses.shape[-1], radius, sigma).to(responses.device, responses.dtype)
    labels = labels.expand_as(responses)
    if negatives is not None and any(negatives):
        positive = torch.tensor([not n for n in negatives], device=responses.device, dtype=responses.dtype)
        labels = labels * positive.view(-1, 1, 1, 1)
    return F.binary_cross_entropy_with_logits(responses, labels, balanced_weights(labels), reduction="sum")


def feature_distillation_loss(student: torch.Tensor, teacher: torch.Tensor) -> torch.Tensor:
    """Mean squared difference of two feature maps, relative to the teacher's mean square.

    Relative, so that the term's size does not depend on the feature width: a student
    that outputs zeros scores 1, one that matches the teacher scores 0.
    """
    if student.shape != teacher.shape:
        raise ValueError(f"student features {tuple(student.shape)} and teacher features "
                         f"{tuple(teacher.shape)} differ in shape")
    return (student - teacher).pow(2).mean() / teacher.pow(2).mean().clamp_min(1e-12)


def response_distillation_loss(student: torch.Tensor, teacher: torch.Tensor) -> torch.Tensor:
    """Mean KL divergence, per response cell, of the student's target probabilities from the teacher's.

    Both are logit maps ``(B, 1, R, R)``; each cell is a Bernoulli (target or not). 0 when the
    student's map equals the teacher's, whatever the teacher's confidence.
    """
    if student.shape != teacher.shape:
        raise ValueError(f"student responses {tuple(student.shape)} and teacher responses "
                         f"{tuple(teacher.shape)} differ in shape")
    target = torch.sigmoid(teacher)
    cross = F.binary_cross_entropy_with_logits(student, target, reduction="none")
    entropy = F.binary_cross_entropy_with_logits(teacher, target, reduction="none")
    return (cross - entropy).mean()


#: response cells around the target's whose size change the scale head learns (the tracker
#: reads the head at its peak, which lands within about a cell of the target)
SCALE_CELL_RADIUS = 1.5


def scale_head_loss(scale_maps: torch.Tensor, log_changes: torch.Tensor, negatives=None) -> torch.Tensor:
    """Smooth L1 between the scale head's maps ``(B, 2, R, R)`` near the map centre and the
    pairs' true log size changes ``(B, 2)``; negative pairs (no target) are left out."""
    size = scale_maps.shape[-1]
    near = response_labels(size, SCALE_CELL_RADIUS).to(scale_maps.device).bool()
    keep = torch.ones(scale_maps.shape[0], dtype=torch.bool, device=scale_maps.device)
    if negatives is not None:
        keep &= ~torch.as_tensor(negatives, dtype=torch.bool, device=scale_maps.device)
    if not bool(keep.any()):
        return scale_maps.sum() * 0.0
    predicted = scale_maps[keep][:, :, near]  # (B', 2, cells)
    target = log_changes.to(scale_maps.device)[keep][:, :, None].expand_as(predicted)
    return F.smooth_l1_loss(predicted, target, beta=0.1)
