"""The paper's speed analysis (Sec. IV, "Speed Analysis"), measured in one process, one thread.

The paper reports, for SiamEvent:

* tracking on real events, event embedding included: 25 fps;
* tracking when the events are already embedded: 120 fps;
* event simulation (ESIM) and tracking run together: 10 fps;
* the edge detector changing the speed from 37 fps to 25 fps.

This script measures the same four quantities with the shipped weights:

1. real events: the RPG recording, each of its five annotated objects, one update
   per GT row (100 Hz), full pipeline (windowing, edge detector, embedding,
   network, response post-processing), edge detector on and off;
2. already embedded: the same updates replayed from their recorded search tensors;
3. simulation + tracking: a video of ``../shared/data/frames`` read frame by frame,
   flow-upsampled to 240 fps, simulated by ESIM and tracked, timed per original frame
   (JPEG decoding included);
4. the baselines (Mitrokhin, CSRT and KCF on event frames) on the RPG sequences,
   in the same process, for the ratios.

    python experiments/speed.py --out $OUT/speed [--weights PATH] [--config fast] [--video DIR] [--frames 60]
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

from siamevent.data.inputs import load_video_input
from siamevent.data.rpg import build_rpg_dataset
from siamevent.evaluation.experiment import run_experiment
from siamevent.evaluation.speed import (
    Timing,
    record_search_tensors,
    simulate_and_track,
    timed_calls,
    timed_updates,
)
from siamevent.io_utils import atomic_write_text
from siamevent.threads import one_thread
from siamevent.tracking.siamevent_tracker import SiamEventTracker

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
DEFAULT_RECORDING = SHARED / "events" / "rpg_dynamic_translation_0.49s"
DEFAULT_VIDEO = SHARED / "frames" / "otb_crossing"
#: the paper's figures, keyed like the rows of our table
PAPER_FPS = {"real events, embedding included (every update runs the network)": "25",
             "already embedded (network and post-processing only)": "120",
             "simulation + tracking": "10",
             "edge detector off -> on": "37 -> 25"}


def merged(timings: list[Timing]) -> Timing:
    return Timing(np.concatenate([t.wall_s for t in timings]), np.concatenate([t.cpu_s for t in timings]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--weights", default=None, help="siamevent checkpoint (default: the shipped one)")
    parser.add_argument("--config", default="fast", help="tracker preset (default fast)")
    parser.add_argument("--recording", type=Path, default=DEFAULT_RECORDING)
    parser.add_argument("--video", type=Path, default=DEFAULT_VIDEO, help="OTB/VOT folder or video to simulate")
    parser.add_argument("--frames", type=int, default=60, help="video frames to simulate and track (default 60)")
    parser.add_argument("--upsample-fps", type=float, default=240.0)
    parser.add_argument("--baselines", default="mitrokhin,csrt,kcf")
    args = parser.parse_args()

    def tracker(**overrides) -> SiamEventTracker:
        return SiamEventTracker.from_pretrained(config=args.config, weights=args.weights, num_threads=1,
                                                **overrides)

    lines = []

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    with one_thread():
        dataset = build_rpg_dataset(args.recording, args.out / "rpg", overwrite=True)
        edge_on, edge_off, embedded, skipped, updates = [], [], [], 0, 0
        for sequence in dataset:
            stream, box, ts = sequence.events(), sequence.init_box, sequence.timestamps_us
            with_edges = tracker()
            edge_on.append(timed_updates(with_edges, stream, box, ts))
            skipped, updates = skipped + with_edges.num_skipped, updates + with_edges.num_updates
            without = tracker(edge_detector=False)
            calls = record_search_tensors(without)
            edge_off.append(timed_updates(without, stream, box, ts))
            embedded.append(timed_calls(without.locator.locate, calls))
        edge_on, edge_off, embedded = merged(edge_on), merged(edge_off), merged(embedded)

        video = load_video_input(args.video)
        count = min(args.frames, video.num_frames)
        boxes = video.boxes
        if boxes is None or not np.all(np.isfinite(boxes[1])):
            print(f"{args.video}: needs a finite GT box at frame 2 to start tracking", file=sys.stderr)
            return 1
        simulated = simulate_and_track(tracker(), itertools.islice(video.iter_frames(), count),
                                       video.timestamps_us[:count], boxes[1], upsample_fps=args.upsample_fps)

    say(f"# Speed analysis ({args.config} tracker, 1 thread)")
    say()
    say(f"Real events: {args.recording.name}, {len(dataset)} objects, {updates} updates at 100 Hz "
        f"({skipped} skipped by the edge detector). Simulation: {video.path.name}, {count} frames "
        f"{video.width}x{video.height} at {video.fps:g} fps, upsampled to {args.upsample_fps:g} fps.")
    say()
    say("| Measure | Paper (fps) | Ours (fps) | Ours, median ms per update |")
    say("|---|---|---|---|")
    ours = {"real events, embedding included (every update runs the network)": (edge_off.fps, edge_off.median_ms),
            "already embedded (network and post-processing only)": (embedded.fps, embedded.median_ms),
            "simulation + tracking": (simulated.fps, simulated.median_ms)}
    for label, (fps, median) in ours.items():
        say(f"| {label} | {PAPER_FPS[label]} | {fps:.1f} | {median:.2f} |")
    say(f"| edge detector off -> on | {PAPER_FPS['edge detector off -> on']} | {edge_off.fps:.1f} -> "
        f"{edge_on.fps:.1f} ({skipped} of {updates} updates skipped) | {edge_off.median_ms:.2f} -> "
        f"{edge_on.median_ms:.2f} |")
    say()
    say(f"Embedded / full pipeline: {embedded.fps / edge_off.fps:.2f}x (paper {120 / 25:.2f}x). "
        f"Edge detector on / off: {edge_on.fps / edge_off.fps:.2f}x (paper {25 / 37:.2f}x).")

    names = [n for n in args.baselines.split(",") if n]
    if names:
        result = run_experiment(dataset.path, names, args.out / "baselines", workers=1,
                                progress=sys.stderr.isatty(),
                                on_failure=lambda t, msg: print(f"{t} failed: {msg}", file=sys.stderr))
        say()
        say("| Tracker on the RPG objects | FPS (updates / compute s) | SiamEvent (edge detector on / off) / it |")
        say("|---|---|---|")
        say(f"| siamevent, edge detector on / off | {edge_on.fps:.1f} / {edge_off.fps:.1f} | 1.00 |")
        for name in names:
            if name in result.trackers:
                fps = result.total_fps[name]
                say(f"| {name} | {fps:.1f} | {edge_on.fps / fps:.2f} / {edge_off.fps / fps:.2f} |")
    atomic_write_text(args.out / "speed.md", "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
