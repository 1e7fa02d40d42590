"""FE108 (Zhang et al., ICCV 2021): DAVIS346 events and APS frames, Vicon GT at the APS frame rate.

Layout::

    ROOT/train.txt, ROOT/test.txt      optional: the split's sequence names
    ROOT/pair.txt                      optional: "<sequence> <first APS frame>" (or "start_frame_idx.txt", comma)
    ROOT/{train,test}/<sequence>/
        events.aedat4                  events and APS frames (DAVIS346, 346x260)
        img/0001.jpg ...               the APS frames the GT rows belong to
        groundtruth_rect.txt           x,y,w,h per image, 0-based pixels

GT row k is APS frame ``first + k`` of ``events.aedat4`` (``first`` from the start-frame file,
else 0). FE240hz (:mod:`.fe240hz`) shares the layout with GT at 240 Hz.
"""

from __future__ import annotations

from pathlib import Path

from siamevent.data.benchmarks.base import (
    ApsFrameSequence, BenchmarkError, images_in, read_boxes_as_given, read_name_list, sequence_folders,
)

SPLITS = ("train", "test")
GT_FILE = "groundtruth_rect.txt"
EVENTS_FILE = "events.aedat4"
FRAMES_DIR = "img"
#: files naming each sequence's first APS frame: pytracking-style FE108 loaders' and VisEvent's scripts'
START_FILES = ("pair.txt", "start_frame_idx.txt")


def is_sequence(folder: Path) -> bool:
    return (folder / GT_FILE).is_file() and (folder / EVENTS_FILE).is_file() and (folder / FRAMES_DIR).is_dir()


def rows_per_image(folder: Path) -> float:
    """GT rows per image of an FE sequence: 1 for FE108, 240 Hz / APS rate for FE240hz."""
    from siamevent.data.inputs import list_images

    images = list_images(folder / FRAMES_DIR)
    rows = sum(1 for line in (folder / GT_FILE).read_text().splitlines() if line.strip())
    return rows / len(images) if images else 0.0


def claims(folder: Path) -> bool:
    return rows_per_image(folder) == 1


def _split_list(root: Path, split: str) -> list[str] | None:
    path = root / f"{split}.txt"
    return read_name_list(path) if path.is_file() else None


def start_frames(root: Path, split: str | None) -> dict[str, int]:
    """Each sequence's first APS frame, from the start-frame files of ``root`` or its split folder."""
    starts: dict[str, int] = {}
    for folder in [root, *([root / split] if split else [])]:
        for name in START_FILES:
            path = folder / name
            if not path.is_file():
                continue
            for lineno, line in enumerate(path.read_text().splitlines(), 1):
                parts = line.replace(",", " ").split()
                if not parts:
                    continue
                try:
                    starts[parts[0]] = int(parts[1])
                except (IndexError, ValueError) as exc:
                    raise BenchmarkError(f"{path}:{lineno}: expected '<sequence> <first frame>', got {line!r}") from exc
    return starts


def open_fe_sequences(root: Path, split: str | None, sequence_class, rows_per_frame_of) -> list:
    starts = start_frames(root, split)
    sequences = []
    for folder in sequence_folders(root, split, splits=SPLITS, is_sequence=is_sequence, split_list=_split_list):
        images = images_in(folder / FRAMES_DIR)
        gt = read_boxes_as_given(folder / GT_FILE)
        sequences.append(sequence_class(folder, gt, images=images, events_file=folder / EVENTS_FILE,
                                        first_frame=starts.get(folder.name, 0),
                                        rows_per_frame=rows_per_frame_of(folder, len(gt), len(images)),
                                        gt_file=folder / GT_FILE))
    return sequences


class FE108Sequence(ApsFrameSequence):
    format = "fe108"


def _one_row_per_image(folder: Path, rows: int, images: int) -> int:
    if rows != images:
        raise BenchmarkError(f"{folder / GT_FILE}: {rows} GT rows but {images} images in {FRAMES_DIR}/; FE108 has "
                             "one row per APS frame (a multiple is FE240hz: --format fe240hz)")
    return 1


def open_sequences(root: Path, split: str | None, *, polygon_rule: str = "axis") -> list:
    return open_fe_sequences(root, split, FE108Sequence, _one_row_per_image)
