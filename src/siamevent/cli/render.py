"""``siamevent render INPUT [--boxes B] [--gt G] --out OUT.mp4``: events in polarity colours with boxes."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "render",
        help="render events (ON blue, OFF red) with boxes drawn on top",
        description=(
            "Render INPUT (an event file or a sequence directory) as a video, one frame per "
            "timestamp showing the events since the previous one, with predicted boxes (green) "
            "and ground truth (yellow). A sequence directory supplies its timestamps and GT."
        ),
    )
    parser.add_argument("input", metavar="INPUT", help="event file or sequence directory")
    parser.add_argument("--boxes", default=None, metavar="B", help="predicted boxes, one x,y,w,h line per timestamp")
    parser.add_argument("--gt", default=None, metavar="G",
                        help="ground-truth boxes (default for a sequence: its groundtruth_rect.txt)")
    times = parser.add_mutually_exclusive_group()
    times.add_argument("--timestamps", default=None, metavar="TS.txt", help="one time in us per line")
    times.add_argument("--every-ms", type=float, default=None, metavar="N",
                       help="a frame every N ms (default for an event file: 33.333)")
    parser.add_argument("--fps", type=float, default=30.0, help="playback frame rate (default 30)")
    parser.add_argument("--out", required=True, metavar="OUT.mp4", help="video to write (.mp4, or .gif)")
    parser.set_defaults(func=run, output_files=("out",))


def run(args: argparse.Namespace) -> int:
    from siamevent.tracking.render import render_input

    path = render_input(args.input, args.out, boxes_path=args.boxes, gt_path=args.gt,
                        timestamps_path=args.timestamps, every_ms=args.every_ms, fps=args.fps)
    print(f"video: {path}")
    return 0
