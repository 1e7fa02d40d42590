"""Validation while training: track held-out sequences with the tracker the run will ship.

The score is the got10k / OTB success score (mean per-sequence success curve, the
init row and NaN rows left out) that ``siamevent evaluate`` prints, so a run's
``val_success`` and an evaluation of its ``best.pt`` agree.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

from torch import nn

from siamevent.evaluation.protocol import Protocol, Run


@dataclass(frozen=True)
class ValidationResult:
    success: float
    per_sequence: dict[str, float]
    seconds: float
    #: TRE only: the success score of the runs from each sequence's first row (OPE's)
    one_pass_success: float | None = None


class Validator:
    """Tracks ``Dataset(val_dir, split)`` with a copy of the network under training, once per
    sequence (OPE) or in the runs of another ``protocol`` (TRE, SRE), as ``siamevent evaluate`` does."""

    def __init__(self, val_dir: str, split: str | None, tracker_preset: str | None,
                 tracker_set: tuple[str, ...] = (), protocol: Protocol = Protocol()):
        from siamevent.data.sequence import Dataset
        from siamevent.tracking.config import parse_tracker_overrides

        self.dataset = Dataset(val_dir, split=split)
        self.tracker_preset = tracker_preset
        self.overrides = parse_tracker_overrides(list(tracker_set))
        self.protocol = protocol

    def _tracker(self, snapshot: nn.Module):
        """A fresh tracker on ``snapshot``, a frozen copy of the network (see ``__call__``)."""
        if snapshot.uses_events:
            from siamevent.tracking.config import tracker_preset
            from siamevent.tracking.siamevent_tracker import SiamEventTracker

            config = tracker_preset(self.tracker_preset or "fast", **self.overrides)
            return SiamEventTracker(snapshot, snapshot.config, config)
        from siamevent.baselines.siamfc_frames import SiamFCFrameTracker

        return SiamFCFrameTracker(input_kind="frames", net=snapshot, config=self.tracker_preset or "paper",
                                  **self.overrides)

    def __call__(self, net: nn.Module) -> ValidationResult:
        from siamevent.evaluation.metrics import mean_curves, pooled_curves, sequence_curves

        start = time.perf_counter()
        # One copy per validation: the network under training keeps its mode and device.
        snapshot = copy.deepcopy(getattr(net, "module", net)).cpu().eval()
        curves, one_pass = {}, {}
        for sequence in self.dataset:
            gt, tracked = sequence.groundtruth, []
            for run in self.protocol.runs(gt):
                result = run.track(self._tracker(snapshot), sequence)
                if run == Run():
                    one_pass[sequence.name] = sequence_curves(result.boxes, gt)
                tracked.append((result.boxes, gt[run.start_row:]))
            curves[sequence.name] = pooled_curves(tracked)
        return ValidationResult(
            success=mean_curves(list(curves.values())).success_score,
            per_sequence={name: round(c.success_score, 4) for name, c in curves.items()},
            seconds=time.perf_counter() - start,
            one_pass_success=(mean_curves(list(one_pass.values())).success_score
                              if self.protocol.name == "tre" else None),
        )
