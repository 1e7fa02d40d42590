"""COESOT (Tang et al., 2022): DAVIS346 color events and frames, GT per frame with absent labels.

Layout (the loaders of the COESOT and EventVOT repositories, CEUTrack/HDETrack)::

    ROOT/{train,test}/list.txt         the split's sequence names (optional here)
    ROOT/{train,test}/<sequence>/
        <sequence>.aedat4              events and APS frames
        <sequence>_aps/frame0000.bmp   the frames, one per GT row (APS frames 0, 1, ... of the file)
        <sequence>_dvs/                event images (not read)
        groundtruth.txt                x,y,w,h per frame, 0-based pixels
        absent.txt                     one flag per frame: 1 = present, 0 = absent
"""

from __future__ import annotations

from pathlib import Path

from siamevent.data.benchmarks.base import ApsFrameSequence, TimedSequence
from siamevent.data.benchmarks.visevent import GT_FILE, open_aps_sequences

SPLITS = ("train", "test")
ABSENT_FILE = "absent.txt"


def _frames_dir(folder: Path) -> str:
    return f"{folder.name}_aps"


def is_sequence(folder: Path) -> bool:
    return (folder / GT_FILE).is_file() and (folder / _frames_dir(folder)).is_dir()


class COESOTSequence(ApsFrameSequence):
    format = "coesot"


class COESOTFramesOnly(TimedSequence):
    format = "coesot"


def open_sequences(root: Path, split: str | None, *, polygon_rule: str = "axis") -> list:
    return open_aps_sequences(root, split, frames_dir=_frames_dir, absent_file=ABSENT_FILE,
                              sequence_class=COESOTSequence, frames_only_class=COESOTFramesOnly,
                              is_sequence_folder=is_sequence)
