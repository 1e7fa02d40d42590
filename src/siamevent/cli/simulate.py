"""``siamevent simulate INPUT --out SEQ_DIR``: a video or OTB/VOT folder -> a sequence of simulated events."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "simulate",
        help="simulate events from a video, an OTB/VOT folder or an image folder",
        description=(
            "Simulate an event camera watching INPUT (an OTB or VOT folder, an image folder "
            "with optional timestamps.txt in seconds, or a video file) and write a sequence "
            "directory: events.h5, groundtruth_rect.txt (0-based), timestamps.txt, meta.json, "
            "frames/ and blur_8/, blur_16/. INPUT may also be a folder of videos (each entry one "
            "of the above): then --out is a dataset folder with one sequence per video, videos "
            "already complete are skipped, and --workers simulates several at once."
        ),
    )
    parser.add_argument(
        "input", metavar="INPUT", help="OTB/VOT folder, image folder, video file, or a folder of these"
    )
    parser.add_argument(
        "--out", required=True, metavar="SEQ_DIR",
        help="sequence directory to write (for a folder of videos: the dataset folder)",
    )
    parser.add_argument(
        "--workers", type=int, default=1, metavar="N",
        help="videos simulated at once, for a folder of videos (default 1)",
    )
    parser.add_argument(
        "--shard", default=None, metavar="K/N",
        help="for a folder of videos: simulate only shard K (from 0) of N, every N-th video of the sorted "
             "list from the K-th, for a job array (the shards may write into the same --out at once)",
    )
    parser.add_argument(
        "--threshold", type=float, default=0.15, metavar="C",
        help="contrast threshold in log intensity, ON and OFF (default 0.15, as in the paper)",
    )
    parser.add_argument(
        "--threshold-sigma", type=float, default=0.0, metavar="S",
        help="std of the per-pixel threshold mismatch (default 0)",
    )
    parser.add_argument(
        "--refractory-us", type=int, default=0, metavar="US", help="pixel dead time after an event (default 0)"
    )
    parser.add_argument(
        "--noise-rate", type=float, default=0.0, metavar="HZ",
        help="shot-noise events per pixel per second (default 0)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed for mismatch and noise (default 0)")
    upsampling = parser.add_mutually_exclusive_group()
    upsampling.add_argument(
        "--upsample-fps", type=float, default=None, metavar="F",
        help="interpolate frames to F fps before simulating (default: 240 when the input is below 100 fps)",
    )
    upsampling.add_argument(
        "--no-upsample", action="store_true", help="simulate from the original frames only"
    )
    parser.add_argument(
        "--fps", type=float, default=None, metavar="F",
        help="input frame rate where the input does not give one: an image folder without timestamps.txt "
        "or a meta.json fps, and over a video container's rate (default 30); timestamps.txt and meta.json "
        "win, and a --fps that disagrees with them is ignored with a warning (edit meta.json to change it)",
    )
    parser.add_argument("--no-blur", action="store_true", help="do not write the blur_8/ and blur_16/ frames")
    parser.add_argument(
        "--overwrite", action="store_true",
        help="replace SEQ_DIR if it exists (for a folder of videos: re-simulate complete videos too)",
    )
    parser.set_defaults(func=run, output_folders=("out",))


def run(args: argparse.Namespace) -> int:
    import time

    from siamevent.data.inputs import load_video_input
    from siamevent.data.simulate_folder import is_video_collection
    from siamevent.data.simulate_sequence import simulate_to_sequence
    from siamevent.simulator import SimulatorConfig

    config = SimulatorConfig(
        threshold_pos=args.threshold,
        threshold_neg=args.threshold,
        threshold_sigma=args.threshold_sigma,
        refractory_us=args.refractory_us,
        shot_noise_rate_hz=args.noise_rate,
        seed=args.seed,
    )
    if is_video_collection(args.input):
        return run_folder(args, config)
    if args.shard:
        from siamevent.errors import SiamEventError

        raise SiamEventError(f"--shard splits a folder of videos; {args.input} is one video")
    start = time.perf_counter()
    video_input = load_video_input(args.input, fps=args.fps)
    sequence = simulate_to_sequence(
        video_input,
        args.out,
        config=config,
        upsample_fps=0 if args.no_upsample else args.upsample_fps,
        blur_ns=() if args.no_blur else (8, 16),
        overwrite=args.overwrite,
    )
    seconds = time.perf_counter() - start
    meta = sequence.meta
    upsampled = f"upsampled to {meta['upsample_fps']:g} fps" if meta["upsample_fps"] else "not upsampled"
    print(
        f"wrote {sequence.path}: {meta['num_frames']} frames ({sequence.width}x{sequence.height}, "
        f"{meta['fps']:g} fps, {upsampled}), {meta['num_events']} events, {seconds:.1f} s"
    )
    return 0


def run_folder(args: argparse.Namespace, config) -> int:
    import sys

    from siamevent.data.simulate_folder import simulate_folder
    from siamevent.shards import Shard

    report = simulate_folder(
        args.input, args.out, config, fps=args.fps,
        upsample_fps=0 if args.no_upsample else args.upsample_fps,
        blur_ns=() if args.no_blur else (8, 16), workers=args.workers, overwrite=args.overwrite,
        shard=Shard.parse(args.shard) if args.shard else None,
    )
    for path in report.removed_staging:
        print(f"removed {path} (staging left by an interrupted run)")
    print(f"{'video':<28} {'status':>9} {'frames':>6} {'events':>12} {'seconds':>8}")
    for r in report.results:
        print(f"{r.name:<28} {r.status:>9} {r.num_frames:>6} {r.num_events:>12,} {r.seconds:>8.1f}")
    for r in report.results:
        if r.status == "failed":
            print(f"siamevent simulate: error: {r.name}: {r.error}", file=sys.stderr)
    print(
        f"{args.out}: {report.count('simulated')} simulated, {report.count('skipped')} already complete, "
        f"{report.count('failed')} failed; {report.num_events:,} events, {report.seconds:.1f} s, "
        f"{report.disk_bytes / 2**30:.2f} GiB on disk"
    )
    return 1 if report.count("failed") else 0
