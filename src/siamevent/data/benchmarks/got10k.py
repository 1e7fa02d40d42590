"""GOT-10k (Huang, Zhao & Huang): frames and GT with absence labels, no events.

Layout (got10k-toolkit's ``got10k.datasets.GOT10k``)::

    ROOT/{train,val,test}/list.txt     the split's sequence names
    ROOT/{train,val,test}/<sequence>/
        00000001.jpg ...               the frames
        groundtruth.txt                x,y,w,h per frame (the test split: the first frame only)
        absence.label                  one flag per frame: 1 = absent
        meta_info.ini                  ``anno_fps: 10Hz`` gives the frame times (default 10 fps)

Boxes are taken as they are, as got10k-toolkit compares them.
"""

from __future__ import annotations

import re
from pathlib import Path

from siamevent.data.benchmarks.base import (
    BenchmarkError, TimedSequence, images_in, mark_absent, read_boxes_as_given, read_flags, sequence_folders,
    uniform_times,
)

SPLITS = ("train", "val", "test")
GT_FILE = "groundtruth.txt"
ABSENCE_FILE = "absence.label"
META_FILE = "meta_info.ini"
DEFAULT_FPS = 10.0


def is_sequence(folder: Path) -> bool:
    return (folder / GT_FILE).is_file() and ((folder / ABSENCE_FILE).is_file() or (folder / META_FILE).is_file())


def _fps(folder: Path) -> float:
    path = folder / META_FILE
    if path.is_file():
        found = re.search(r"anno_fps\s*[:=]\s*([0-9.]+)", path.read_text(errors="replace"))
        if found and float(found.group(1)) > 0:
            return float(found.group(1))
    return DEFAULT_FPS


class GOT10kSequence(TimedSequence):
    format = "got10k"


def open_sequences(root: Path, split: str | None, *, polygon_rule: str = "axis") -> list:
    sequences = []
    for folder in sequence_folders(root, split, splits=SPLITS, is_sequence=is_sequence, list_name="list.txt"):
        images = images_in(folder)
        gt = read_boxes_as_given(folder / GT_FILE)
        if len(gt) == 1 and len(images) > 1:
            raise BenchmarkError(f"{folder / GT_FILE}: one GT row for {len(images)} frames (GOT-10k withholds the "
                                 "test split's GT); evaluate --split val or train")
        if (folder / ABSENCE_FILE).is_file():
            gt = mark_absent(gt, read_flags(folder / ABSENCE_FILE, len(gt)) == 1)
        sequences.append(GOT10kSequence(folder, gt, uniform_times(len(gt), _fps(folder)), frame_files=images,
                                        gt_file=folder / GT_FILE))
    return sequences
