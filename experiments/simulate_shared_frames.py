"""Simulate every shared real video into one dataset of event sequences.

Runs :func:`siamevent.data.simulate_sequence.simulate_to_sequence` with the default
simulator (thresholds 0.15, ideal sensor), automatic upsampling (240 fps below
100 fps) and blur_8/blur_16, on each folder of ``$SIAMEVENT_DATA/frames`` (default
``../shared/data``) and on ``simulator/vid2e_camera_pan``, then prints a table.

    python experiments/simulate_shared_frames.py --out $OUT/shared_sim
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from siamevent.data.inputs import load_video_input
from siamevent.data.simulate_sequence import simulate_to_sequence
from siamevent.errors import SiamEventError

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_inputs(data_dir: Path) -> list[Path]:
    frames = sorted(p for p in (data_dir / "frames").iterdir() if p.is_dir())
    return frames + [data_dir / "simulator" / "vid2e_camera_pan"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=REPO_ROOT / "out" / "shared_sim",
        help="dataset directory to write (default: out/shared_sim, git-ignored)",
    )
    parser.add_argument(
        "--data", type=Path,
        default=Path(os.environ.get("SIAMEVENT_DATA", REPO_ROOT.parent / "shared" / "data")),
        help="the shared data directory (default: $SIAMEVENT_DATA or ../shared/data)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace sequences that already exist")
    args = parser.parse_args(argv)

    header = f"{'sequence':<26} {'frames':>6} {'fps':>7} {'upsampled-to':>12} {'events':>11} {'seconds':>8}"
    print(header, flush=True)
    print("-" * len(header), flush=True)
    total_events, total_seconds, written = 0, 0.0, 0
    for folder in shared_inputs(args.data):
        start = time.perf_counter()
        try:
            video = load_video_input(folder)
            sequence = simulate_to_sequence(video, args.out / folder.name, overwrite=args.overwrite)
        except SiamEventError as exc:
            print(f"{folder.name}: error: {exc}", file=sys.stderr, flush=True)
            return 1
        seconds = time.perf_counter() - start
        meta = sequence.meta
        upsampled = f"{meta['upsample_fps']:g}" if meta["upsample_fps"] else "-"
        row = (
            f"{folder.name:<26} {meta['num_frames']:>6} {meta['fps']:>7.1f} {upsampled:>12} "
            f"{meta['num_events']:>11,} {seconds:>8.1f}"
        )
        print(row, flush=True)
        total_events += meta["num_events"]
        total_seconds += seconds
        written += 1
    print(f"{'total':<26} {'':>6} {'':>7} {'':>12} {total_events:>11,} {total_seconds:>8.1f}")
    print(f"\nwrote {written} sequences under {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
