"""FE240hz (Zhang et al., CVPR 2022 / 2023): FE108's recordings with the Vicon GT at 240 Hz.

The layout is FE108's (:mod:`.fe108`); ``groundtruth_rect.txt`` holds m rows per APS frame
(m = 240 Hz / the APS rate, an integer). The m rows of a frame interval are spaced evenly
between that frame's time and the next's; frame trackers see the latest APS frame at each row.
"""

from __future__ import annotations

from pathlib import Path

from siamevent.data.benchmarks.base import ApsFrameSequence, BenchmarkError
from siamevent.data.benchmarks.fe108 import GT_FILE, SPLITS, is_sequence, open_fe_sequences, rows_per_image

__all__ = ["SPLITS", "is_sequence", "claims", "open_sequences", "FE240hzSequence"]


def claims(folder: Path) -> bool:
    ratio = rows_per_image(folder)
    return ratio > 1 and ratio == int(ratio)


class FE240hzSequence(ApsFrameSequence):
    format = "fe240hz"


def _rows_per_frame(folder: Path, rows: int, images: int) -> int:
    if rows <= images or rows % images:
        raise BenchmarkError(f"{folder / GT_FILE}: {rows} GT rows for {images} APS frames; FE240hz has a whole "
                             "number (above 1) of rows per frame (one per frame is FE108: --format fe108)")
    return rows // images


def open_sequences(root: Path, split: str | None, *, polygon_rule: str = "axis") -> list:
    return open_fe_sequences(root, split, FE240hzSequence, _rows_per_frame)
