"""Evaluation protocols of the OTB benchmark (Wu, Lim & Yang, CVPR 2013): OPE and TRE.

* **OPE** (one-pass evaluation): each tracker starts once, on the first GT row, and runs to the end.
* **TRE** (temporal robustness evaluation): each sequence is cut into ``segments`` parts (OTB: 20)
  and the tracker starts again at the first row of each, on that row's GT box, and runs to the
  end of the sequence. A sequence's curves pool the rows of all its runs (OTB's ``perfPlot``
  divides by the frames of all segments together), so a late start, being short, weighs less.

TRE scores a tracker on many starts per sequence instead of one, so one early loss weighs less:
it is the lower-variance measure when few sequences are at hand.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from siamevent.errors import ConfigError

#: segments per sequence in OTB's TRE
OTB_TRE_SEGMENTS = 20


@dataclass(frozen=True)
class Protocol:
    name: Literal["ope", "tre"] = "ope"
    segments: int = OTB_TRE_SEGMENTS

    def __post_init__(self):
        if self.name not in ("ope", "tre"):
            raise ConfigError(f"protocol {self.name!r}: choose 'ope' or 'tre'")
        if self.segments < 1:
            raise ConfigError(f"--segments must be at least 1, got {self.segments}")

    def starts(self, groundtruth: np.ndarray) -> list[int]:
        """The GT rows a tracker starts from: ``[0]`` for OPE."""
        return [0] if self.name == "ope" else segment_starts(groundtruth, self.segments)

    def settings(self) -> dict:
        """What an evaluation records of the protocol (nothing for OPE, so older runs still resume)."""
        return {} if self.name == "ope" else {"protocol": {"name": self.name, "segments": self.segments}}


def segment_starts(groundtruth: np.ndarray, segments: int) -> list[int]:
    """First rows of ``segments`` equal parts of a sequence, each moved on to its first row with a
    GT box (a target out of view cannot start a tracker), keeping only starts that leave a row to
    score after them. Row 0 always starts (OTB: the first segment is OPE's run)."""
    gt = np.asarray(groundtruth, dtype=np.float64)
    has_box = np.all(np.isfinite(gt), axis=1) & (gt[:, 2] > 0) & (gt[:, 3] > 0)
    num_rows = len(gt)
    starts = []
    for k in range(segments):
        begin, end = (k * num_rows) // segments, ((k + 1) * num_rows) // segments
        usable = np.flatnonzero(has_box[begin:end])
        if len(usable) and begin + usable[0] < num_rows - 1:
            starts.append(int(begin + usable[0]))
    return starts if 0 in starts else [0, *starts]
