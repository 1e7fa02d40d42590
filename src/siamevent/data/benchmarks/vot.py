"""VOT (2013-2019 short-term): frames and GT (boxes or rotated polygons), no events.

Layout::

    ROOT/list.txt                      optional: the sequence names
    ROOT/<sequence>/color/00000001.jpg ... (or beside the GT, or in img/: as ``siamevent simulate`` reads VOT)
    ROOT/<sequence>/groundtruth.txt    x,y,w,h or x1,y1,...,x4,y4 per frame, 1-based (converted to 0-based)

Polygons become boxes by ``polygon_rule`` (``axis``, the default, or got10k's ``area``;
:func:`siamevent.data.inputs.polygons_to_boxes`).
"""

from __future__ import annotations

from pathlib import Path

from siamevent.data.benchmarks.otb import VideoFolderSequence, open_video_folders

SPLITS: tuple[str, ...] = ()
GT_FILE = "groundtruth.txt"
#: files of GOT-10k and EventVOT sequences, which a VOT one lacks
OTHER_LAYOUT_FILES = ("absence.label", "meta_info.ini", "cover.label", "absent.txt")


def _has_images(folder: Path) -> bool:
    from siamevent.data.inputs import IMAGE_SUFFIXES

    return any(p.suffix.lower() in IMAGE_SUFFIXES for p in folder.iterdir() if p.is_file())


def is_sequence(folder: Path) -> bool:
    from siamevent.data.inputs import IMAGE_SUBDIRS

    if not (folder / GT_FILE).is_file() or any((folder / name).is_file() for name in OTHER_LAYOUT_FILES):
        return False
    return _has_images(folder) or any((folder / sub).is_dir() and _has_images(folder / sub) for sub in IMAGE_SUBDIRS)


class VOTSequence(VideoFolderSequence):
    format = "vot"


def open_sequences(root: Path, split: str | None, *, polygon_rule: str = "axis") -> list:
    return open_video_folders(root, split, is_sequence_folder=is_sequence, sequence_class=VOTSequence,
                              polygon_rule=polygon_rule, list_name="list.txt")
