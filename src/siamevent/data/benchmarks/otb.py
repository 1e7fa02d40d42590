"""OTB (Wu, Lim & Yang): frames and GT, no events.

Layout::

    ROOT/<sequence>/img/0001.jpg ...   the frames
    ROOT/<sequence>/groundtruth_rect.txt   x y w h per frame, 1-based (converted to 0-based)

Read by :func:`siamevent.data.inputs.load_video_input`, as ``siamevent simulate`` reads it
(frame times from ``timestamps.txt``, ``meta.json`` ``fps`` or 30 fps). Event trackers need
events: ``siamevent simulate ROOT --out DATASET`` first.
"""

from __future__ import annotations

from pathlib import Path

from siamevent.data.benchmarks.base import TimedSequence, invalid_rows_to_nan, sequence_folders

SPLITS: tuple[str, ...] = ()
GT_FILE = "groundtruth_rect.txt"


def is_sequence(folder: Path) -> bool:
    return ((folder / GT_FILE).is_file() and (folder / "img").is_dir() and not (folder / "events.aedat4").is_file()
            and not (folder / "events.h5").is_file())


class VideoFolderSequence(TimedSequence):
    """A frames-and-GT folder read by ``load_video_input`` (OTB, VOT)."""

    format = "otb"


def open_video_folders(root: Path, split: str | None, *, is_sequence_folder, sequence_class, polygon_rule="axis",
                       list_name: str | None = None) -> list:
    from siamevent.data.inputs import load_video_input

    sequences = []
    for folder in sequence_folders(root, split, splits=(), is_sequence=is_sequence_folder, list_name=list_name):
        video = load_video_input(folder, polygon_rule=polygon_rule)
        sequences.append(sequence_class(folder, invalid_rows_to_nan(video.boxes), video.timestamps_us,
                                        frame_files=list(video.frame_paths), sensor_size=(video.width, video.height),
                                        gt_file=folder / video.source["gt_file"]))
    return sequences


def open_sequences(root: Path, split: str | None, *, polygon_rule: str = "axis") -> list:
    return open_video_folders(root, split, is_sequence_folder=is_sequence, sequence_class=VideoFolderSequence)
