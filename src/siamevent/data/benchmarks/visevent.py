"""VisEvent (Wang et al., 2021): DAVIS346 events and frames, GT per frame with absent labels.

Layout::

    ROOT/{train,test}/list.txt         optional: the split's sequence names
    ROOT/{train,test}/<sequence>/
        <sequence>.aedat4              events and APS frames (absent for the sequences made from video)
        vis_imgs/*.bmp                 the frames, one per GT row (APS frames 0, 1, ... of the file)
        event_imgs/*.bmp               event images (not read: events come from the .aedat4)
        groundtruth.txt                x,y,w,h per frame, 0-based pixels
        absent_label.txt               one flag per frame: 1 = present, 0 = absent

Sequences without an ``.aedat4`` run with frame trackers only, at VisEvent's nominal 25 fps.
"""

from __future__ import annotations

from pathlib import Path

from siamevent.data.benchmarks.base import (
    ApsFrameSequence, TimedSequence, images_in, mark_absent, read_boxes_as_given, read_flags, sequence_folders,
    single_file, uniform_times,
)

SPLITS = ("train", "test")
GT_FILE = "groundtruth.txt"
ABSENT_FILE = "absent_label.txt"
FRAMES_DIR = "vis_imgs"
#: the frame rate of VisEvent's annotations (AFNet's README: "25Hz annotation frequency")
NOMINAL_FPS = 25.0


def is_sequence(folder: Path) -> bool:
    return (folder / GT_FILE).is_file() and (folder / FRAMES_DIR).is_dir()


class VisEventSequence(ApsFrameSequence):
    format = "visevent"


class VisEventFramesOnly(TimedSequence):
    format = "visevent"


def open_aps_sequences(root: Path, split: str | None, *, frames_dir, absent_file: str, sequence_class,
                       frames_only_class, is_sequence_folder) -> list:
    """VisEvent-style folders (and COESOT's): frames, GT, present flags (1 = present), an optional .aedat4."""
    sequences = []
    for folder in sequence_folders(root, split, splits=SPLITS, is_sequence=is_sequence_folder, list_name="list.txt"):
        images = images_in(folder / frames_dir(folder))
        gt = read_boxes_as_given(folder / GT_FILE)
        if (folder / absent_file).is_file():
            gt = mark_absent(gt, read_flags(folder / absent_file, len(gt)) == 0)
        events_file = single_file(folder, "*.aedat4", f"{folder.name}.aedat4")
        if events_file is None:
            sequences.append(frames_only_class(folder, gt, uniform_times(len(gt), NOMINAL_FPS), frame_files=images,
                                               gt_file=folder / GT_FILE))
        else:
            sequences.append(sequence_class(folder, gt, images=images, events_file=events_file,
                                            gt_file=folder / GT_FILE))
    return sequences


def open_sequences(root: Path, split: str | None, *, polygon_rule: str = "axis") -> list:
    return open_aps_sequences(root, split, frames_dir=lambda _folder: FRAMES_DIR, absent_file=ABSENT_FILE,
                              sequence_class=VisEventSequence, frames_only_class=VisEventFramesOnly,
                              is_sequence_folder=is_sequence)
