"""Simulate a whole folder of videos: one sequence directory per video, in parallel, resumable.

A *video collection* is a folder that is not itself a video (no images of its own, no
GT file) and whose entries are videos that :func:`~siamevent.data.inputs.load_video_input`
reads: OTB / VOT / image folders, or video files. ``../shared/data/train`` is one.

Each video is written by :func:`~siamevent.data.simulate_sequence.simulate_to_sequence`,
which stages everything in a hidden folder beside the output and renames it into place
only when the sequence is whole. So an output directory that exists is complete, and a
run killed at any moment leaves only staging folders, which the next run removes before
it starts (they carry our prefixes, so nothing else is touched).
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from siamevent.data.inputs import IMAGE_SUBDIRS, OTB_GT_FILE, VIDEO_SUFFIXES, VOT_GT_FILE, list_images
from siamevent.data.sequence import (
    EVENTS_FILE,
    SPLITS_FILE,
    Sequence,
    is_replaceable_sequence,
    remove_stale_staging,
)
from siamevent.errors import SequenceError, SiamEventError
from siamevent.io_utils import atomic_write_text
from siamevent.simulator import SimulatorConfig

def is_video_collection(path: str | os.PathLike) -> bool:
    """True when ``path`` is a folder of videos rather than one video."""
    path = Path(path)
    if not path.is_dir() or (path / OTB_GT_FILE).is_file() or (path / VOT_GT_FILE).is_file():
        return False
    if (path / EVENTS_FILE).is_file() or list_images(path):
        return False
    if any((path / sub).is_dir() and list_images(path / sub) for sub in IMAGE_SUBDIRS):
        return False
    return bool(video_entries(path))


def video_entries(path: Path) -> list[Path]:
    """The videos in a collection, sorted by name: visible subfolders and video files."""
    entries = []
    for entry in sorted(path.iterdir()):
        if entry.name.startswith("."):
            continue
        if entry.is_dir() or (entry.is_file() and entry.suffix.lower() in VIDEO_SUFFIXES):
            entries.append(entry)
    return entries


def output_name(entry: Path) -> str:
    return entry.stem if entry.is_file() else entry.name


@dataclass
class VideoResult:
    name: str
    status: str  # "simulated", "skipped" or "failed"
    num_frames: int = 0
    num_events: int = 0
    seconds: float = 0.0
    error: str = ""


@dataclass
class FolderReport:
    out_dir: Path
    results: list[VideoResult] = field(default_factory=list)
    seconds: float = 0.0
    disk_bytes: int = 0
    removed_staging: list[Path] = field(default_factory=list)

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.results)

    @property
    def num_events(self) -> int:
        return sum(r.num_events for r in self.results if r.status != "failed")


def _use_a_thread_lock_for_tqdm() -> None:
    # tqdm's default lock is a multiprocessing semaphore, registered by the worker that makes it.
    # Pool.terminate() kills a worker before it can release that (the resource tracker then
    # warns of "leaked semaphore objects"); the workers' bars are disabled, so a thread lock loses nothing.
    tqdm.set_lock(threading.RLock())


def _simulate_one(job: tuple) -> VideoResult:
    """One video: ``job`` is (entry, out, config, fps, upsample_fps, blur_ns), one argument for Pool.imap."""
    from siamevent.data.inputs import load_video_input
    from siamevent.data.simulate_sequence import simulate_to_sequence

    entry, out, config, fps, upsample_fps, blur_ns = job
    name = Path(out).name
    start = time.perf_counter()
    try:
        video = load_video_input(entry, fps=fps)
        sequence = simulate_to_sequence(
            video, out, config=config, upsample_fps=upsample_fps,
            blur_ns=blur_ns, overwrite=True, progress=False,
        )
    except SiamEventError as exc:
        return VideoResult(name, "failed", seconds=time.perf_counter() - start, error=str(exc))
    meta = sequence.meta
    return VideoResult(name, "simulated", meta["num_frames"], meta["num_events"], time.perf_counter() - start)


def directory_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def simulate_folder(
    collection: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: SimulatorConfig = SimulatorConfig(),
    *,
    fps: float | None = None,
    upsample_fps: float | None = None,
    blur_ns: tuple[int, ...] = (8, 16),
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
) -> FolderReport:
    """Simulate every video of ``collection`` into ``out_dir/NAME``; complete ones are skipped.

    ``overwrite`` re-simulates videos whose sequence already exists. Failures of single
    videos are reported in the result (the others still run).
    """
    collection, out_dir = Path(collection), Path(out_dir)
    if not is_video_collection(collection):
        raise SequenceError(f"{collection}: not a folder of videos (each entry an OTB/VOT/image folder or a video file)")
    if workers < 1:
        raise SequenceError(f"--workers {workers}: must be at least 1")
    entries = video_entries(collection)
    names = [output_name(e) for e in entries]
    if len(set(names)) != len(names):
        raise SequenceError(f"{collection}: two entries share a name once extensions are dropped; rename one")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SequenceError(f"{out_dir}: cannot create the output folder ({exc.strerror}); choose another --out") from exc
    if not os.access(out_dir, os.W_OK):
        raise SequenceError(f"{out_dir}: not writable; choose another --out")

    report = FolderReport(out_dir)
    if (collection / SPLITS_FILE).is_file():
        # The split names travel with the sequences, so --data OUT --split train works on the output.
        atomic_write_text(out_dir / SPLITS_FILE, (collection / SPLITS_FILE).read_text())
    report.removed_staging = remove_stale_staging(out_dir, set(names))
    start = time.perf_counter()
    todo = []
    for entry, name in zip(entries, names):
        target = out_dir / name
        if target.exists() and not overwrite:
            if is_replaceable_sequence(target):
                meta = Sequence(target).meta
                report.results.append(VideoResult(name, "skipped", meta.get("num_frames", 0), meta.get("num_events", 0)))
                continue
            report.results.append(VideoResult(
                name, "failed", error=f"{target}: exists but is not a complete sequence; move it away or pass --overwrite"
            ))
            continue
        todo.append((entry, target))

    bar = tqdm(total=len(todo), desc="simulate", unit="video", disable=not progress)
    args = [(str(e), str(t), config, fps, upsample_fps, tuple(blur_ns)) for e, t in todo]
    if workers == 1 or len(todo) <= 1:
        results = map(_simulate_one, args)
        pool = None
    else:
        # spawn, not fork: a process that already ran numba's or torch's OpenMP cannot fork safely.
        # A Pool, not a ProcessPoolExecutor: leaving its block on Ctrl-C or SIGTERM terminates the
        # workers, where the executor would first simulate every video still queued.
        pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_use_a_thread_lock_for_tqdm)
        results = pool.imap_unordered(_simulate_one, args)
    try:
        for result in results:
            report.results.append(result)
            bar.set_postfix_str(result.name)
            bar.update()
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
            pool.join()
    report.results.sort(key=lambda r: r.name)
    report.seconds = time.perf_counter() - start
    report.disk_bytes = sum(directory_bytes(out_dir / r.name) for r in report.results if r.status != "failed")
    return report

