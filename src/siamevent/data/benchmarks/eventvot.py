"""EventVOT (Wang et al., CVPR 2024): Prophesee EVK4 HD events (1280x720), GT per event image.

Layout (the dataset README and HDETrack's loader)::

    ROOT/{train,val,test}/list.txt     optional: the split's sequence names
    ROOT/{train,val,test}/<sequence>/
        <sequence>.csv                 raw events, one a line: x,y,p,t (t in us, Metavision's CSV)
        img/*.bmp                      event images, one per GT row (not APS frames: frame trackers do not run)
        groundtruth.txt                x,y,w,h per row, 0-based pixels
        absent.txt                     one flag per row: 1 = present, 0 = absent

The dataset states no time per image. The rows are taken to split the recording into equal
windows, row k at the end of window k: ``t_first + (k + 1) * (t_last - t_first) / N``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from siamevent.data.benchmarks.base import (
    BenchmarkError, BenchmarkSequence, images_in, mark_absent, read_boxes_as_given, read_flags, sequence_folders,
    single_file,
)

SPLITS = ("train", "val", "test")
GT_FILE = "groundtruth.txt"
ABSENT_FILE = "absent.txt"
IMAGES_DIR = "img"
#: Metavision's CSV columns
CSV_COLUMNS = "x,y,p,t"


def is_sequence(folder: Path) -> bool:
    return ((folder / GT_FILE).is_file() and (folder / ABSENT_FILE).is_file() and (folder / IMAGES_DIR).is_dir()
            and single_file(folder, "*.csv", f"{folder.name}.csv") is not None)


def _csv_read_options(path: Path) -> dict:
    """Columns x,y,p,t in us; a first line of column names, if the file has one, names them instead."""
    with open(path, encoding="utf-8", errors="replace") as handle:
        first = handle.readline().strip()
    named = bool(first) and not first.replace(",", " ").split()[0].lstrip("-").replace(".", "", 1).isdigit()
    return {"t_unit": "us", **({} if named else {"columns": CSV_COLUMNS})}


class EventVOTSequence(BenchmarkSequence):
    format = "eventvot"

    def row_times_us(self) -> np.ndarray:
        from siamevent.events.io import describe_events

        summary = describe_events(self.events_file, width=self.width, height=self.height, **self.events_read)
        if not summary["num_events"]:
            raise BenchmarkError(f"{self.events_file}: holds no events, so its GT rows have no times")
        first, last, rows = summary["t_first_us"], summary["t_last_us"], len(self.groundtruth)
        return first + np.round(np.arange(1, rows + 1) * ((last - first) / rows)).astype(np.int64)


def open_sequences(root: Path, split: str | None, *, polygon_rule: str = "axis") -> list:
    sequences = []
    for folder in sequence_folders(root, split, splits=SPLITS, is_sequence=is_sequence, list_name="list.txt"):
        gt = read_boxes_as_given(folder / GT_FILE)
        gt = mark_absent(gt, read_flags(folder / ABSENT_FILE, len(gt)) == 0)
        events_file = single_file(folder, "*.csv", f"{folder.name}.csv")
        images = images_in(folder / IMAGES_DIR)
        if len(images) != len(gt):
            raise BenchmarkError(f"{folder / GT_FILE}: {len(gt)} GT rows but {len(images)} images in {IMAGES_DIR}/")
        from PIL import Image

        with Image.open(images[0]) as image:  # event images are rendered at the sensor's size
            size = (int(image.size[0]), int(image.size[1]))
        sequences.append(EventVOTSequence(folder, gt, events_file=events_file, sensor_size=size,
                                          events_read=_csv_read_options(events_file), gt_file=folder / GT_FILE))
    return sequences
