"""Evaluation protocols of the OTB benchmark (Wu, Lim & Yang, CVPR 2013): OPE, TRE and SRE.

* **OPE** (one-pass evaluation): each tracker starts once, on the first GT row, and runs to the end.
* **TRE** (temporal robustness evaluation): each sequence is cut into ``segments`` parts (OTB: 20)
  and the tracker starts again at the first row of each, on that row's GT box, and runs to the
  end of the sequence.
* **SRE** (spatial robustness evaluation): twelve runs from the first row, each from a perturbed
  init box: the centre moved by 10 % of the box size in eight directions (four sides, four
  corners), or the box scaled about its centre by 0.8, 0.9, 1.1 and 1.2; clipped to the image, as
  OTB's ``shiftInitBB`` does.

For TRE and SRE a sequence's curves pool the rows of all its runs, each less its init row (OTB's
``perfPlot`` divides by the frames of all runs together), so a late, short TRE run weighs less.
Many runs per sequence instead of one make one early loss weigh less: TRE is the lower-variance
measure when few sequences are at hand.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from siamevent.errors import ConfigError

#: segments per sequence in OTB's TRE
OTB_TRE_SEGMENTS = 20
#: SRE's init-box perturbations: (name, centre shift in box widths / heights, scale)
SRE_SHIFTS = (
    ("left", (-0.1, 0.0), 1.0), ("right", (0.1, 0.0), 1.0), ("up", (0.0, -0.1), 1.0), ("down", (0.0, 0.1), 1.0),
    ("top_left", (-0.1, -0.1), 1.0), ("top_right", (0.1, -0.1), 1.0),
    ("bottom_left", (-0.1, 0.1), 1.0), ("bottom_right", (0.1, 0.1), 1.0),
    ("scale_0.8", (0.0, 0.0), 0.8), ("scale_0.9", (0.0, 0.0), 0.9),
    ("scale_1.1", (0.0, 0.0), 1.1), ("scale_1.2", (0.0, 0.0), 1.2),
)
_SHIFTS = {name: (offset, scale) for name, offset, scale in SRE_SHIFTS}


@dataclass(frozen=True)
class Run:
    """One run of a tracker on a sequence: from GT row ``start_row``, on that row's box, or on
    the first box perturbed by SRE's ``shift``."""

    start_row: int = 0
    shift: str | None = None

    def stem(self, sequence: str) -> str:
        """The result files' name: the sequence's for the unperturbed run from row 0 (got10k's)."""
        if self.shift is not None:
            return f"{sequence}_sre_{self.shift}"
        return sequence if self.start_row == 0 else f"{sequence}_start{self.start_row}"

    def init_box(self, groundtruth: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
        box = np.asarray(groundtruth[self.start_row], dtype=np.float64)
        return box if self.shift is None else shifted_box(box, self.shift, image_size)

    def track(self, tracker, sequence):
        """``tracker.track_sequence`` started as this run starts (OPE's run: the sequence's defaults)."""
        if self == Run():
            return tracker.track_sequence(sequence)
        return tracker.track_sequence(
            sequence, init_box=self.init_box(sequence.groundtruth, (sequence.width, sequence.height)),
            timestamps_us=sequence.timestamps_us[self.start_row:] if self.start_row else None)


def shifted_box(box, shift: str, image_size: tuple[int, int]) -> np.ndarray:
    """``box`` (x, y, w, h) perturbed by SRE's ``shift``, clipped to the ``(width, height)`` image."""
    (dx, dy), scale = _SHIFTS[shift]
    x, y, w, h = (float(v) for v in box)
    cx, cy = x + w / 2.0 + dx * w, y + h / 2.0 + dy * h
    w, h = w * scale, h * scale
    x0, y0 = max(cx - w / 2.0, 0.0), max(cy - h / 2.0, 0.0)
    x1, y1 = min(cx + w / 2.0, float(image_size[0])), min(cy + h / 2.0, float(image_size[1]))
    return np.array([x0, y0, max(x1 - x0, 1.0), max(y1 - y0, 1.0)])


@dataclass(frozen=True)
class Protocol:
    name: Literal["ope", "tre", "sre"] = "ope"
    segments: int = OTB_TRE_SEGMENTS

    def __post_init__(self):
        if self.name not in ("ope", "tre", "sre"):
            raise ConfigError(f"protocol {self.name!r}: choose 'ope', 'tre' or 'sre'")
        if self.segments < 1:
            raise ConfigError(f"--segments must be at least 1, got {self.segments}")

    def runs(self, groundtruth: np.ndarray) -> list[Run]:
        """The runs of one sequence: one for OPE."""
        if self.name == "tre":
            return [Run(row) for row in segment_starts(groundtruth, self.segments)]
        if self.name == "sre":
            return [Run(0, name) for name, _, _ in SRE_SHIFTS]
        return [Run()]

    def summary(self, runs_of: dict[str, list[Run]]) -> dict:
        """What ``results.json`` says of the protocol, given each sequence's runs."""
        if self.name == "tre":
            return {"name": "tre", "segments": self.segments,
                    "starts": {name: [run.start_row for run in runs] for name, runs in runs_of.items()}}
        if self.name == "sre":
            return {"name": "sre", "shifts": [name for name, _, _ in SRE_SHIFTS]}
        return {"name": "ope"}

    def settings(self) -> dict:
        """What an evaluation records of the protocol (nothing for OPE, so older runs still resume)."""
        if self.name == "ope":
            return {}
        return {"protocol": {"name": self.name, **({"segments": self.segments} if self.name == "tre" else {})}}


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
