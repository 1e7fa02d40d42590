"""``siamevent render INPUT [--boxes B] [--gt G] --out OUT.mp4``: events in polarity colours with boxes.

``siamevent render INPUT --at-s T --out frame.png``: one still in sensor coordinates, to pick an init box.
"""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "render",
        help="render events (ON blue, OFF red) with boxes drawn on top, or one still at a time",
        description=(
            "Render INPUT (an event file or a sequence directory) as a video, one frame per "
            "timestamp showing the events since the previous one, with predicted boxes (green) "
            "and ground truth (yellow). A sequence directory supplies its timestamps and GT. "
            "The video is H.264 (.mp4) or a .gif; a strip under the events gives the time and the scale. "
            "With --at-s or --at-us: one still (.png) of the events just before that time, with axes "
            "and a grid in sensor pixels, to read off an init box for track --init."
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
    times.add_argument("--at-s", type=float, default=None, metavar="T",
                       help="one still: the events up to T seconds after the first event")
    times.add_argument("--at-us", type=int, default=None, metavar="T",
                       help="one still: the events up to the absolute time T in us (the file's clock)")
    parser.add_argument("--window-ms", type=float, default=1000.0 / 30.0, metavar="N",
                        help="still: show the events of the N ms up to the time (default 33.333)")
    parser.add_argument("--zoom", type=int, default=None, metavar="K",
                        help="still: K image pixels per sensor pixel (default: the video's scale, "
                             "at least 480 pixels on the long side)")
    parser.add_argument("--fps", type=float, default=30.0, help="playback frame rate (default 30)")
    parser.add_argument("--out", required=True, metavar="OUT.mp4",
                        help="video to write (.mp4 or .gif), or with --at-s a still (.png)")
    parser.set_defaults(func=run, output_files=("out",))


def run(args: argparse.Namespace) -> int:
    from siamevent.errors import SiamEventError

    if args.at_s is not None or args.at_us is not None:
        from siamevent.tracking.sensor_view import render_still

        if args.boxes is not None or args.gt is not None:
            raise SiamEventError("--boxes and --gt draw on a video; a still (--at-s) shows the events only")
        still = render_still(args.input, args.out, at_s=args.at_s, at_us=args.at_us,
                             window_ms=args.window_ms, zoom=args.zoom)
        print(f"still: {still['out']} (t = {still['t_us']} us, {still['events']:,} events, "
              f"zoom {still['zoom']}x: axes in sensor pixels)")
        return 0
    from pathlib import Path

    from siamevent.tracking.render import render_input
    from siamevent.tracking.sensor_view import STILL_SUFFIXES

    if Path(args.out).suffix.lower() in STILL_SUFFIXES:
        raise SiamEventError(f"--out {args.out}: a still needs its time: pass --at-s T (seconds after the first "
                             "event) or --at-us T; a video is .mp4 or .gif")

    path = render_input(args.input, args.out, boxes_path=args.boxes, gt_path=args.gt,
                        timestamps_path=args.timestamps, every_ms=args.every_ms, fps=args.fps)
    print(f"video: {path}")
    return 0
