"""``siamevent demo``: generate a scene, track it with the shipped weights, write a video."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="track a generated scene with the shipped weights and write a video",
        description=(
            "Generate one procedural scene, track its target with the shipped weights and write "
            "demo.mp4 (H.264), boxes.txt and the scene's sequence directory into --out; "
            "prints the success score (OTB success AUC against the scene's ground truth, 0-1)."
        ),
    )
    parser.add_argument("--out", default="siamevent-demo", metavar="DIR", help="output folder (default ./siamevent-demo)")
    parser.add_argument("--config", default="fast", choices=("fast", "paper"), help="tracker preset (default fast)")
    parser.add_argument("--weights", default=None, metavar="PATH", help="checkpoint (default: the shipped weights)")
    parser.add_argument("--seed", type=int, default=None, help="scene seed (default 8, a typical scene)")
    parser.set_defaults(func=run, output_folders=("out",))


def run(args: argparse.Namespace) -> int:
    from siamevent.cli.track import success_phrase
    from siamevent.pipelines import run_demo

    options = {} if args.seed is None else {"seed": args.seed}
    summary = run_demo(args.out, config=args.config, weights=args.weights, **options)
    print(f"{summary['frames']} frames in {summary['seconds']:.3f} s ({summary['fps']} fps)")
    print(success_phrase(summary["success"]))
    print(f"boxes: {summary['out']}")
    print(f"video: {summary['video']}")
    return 0
