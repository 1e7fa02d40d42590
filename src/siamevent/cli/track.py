"""``siamevent track INPUT --init x,y,w,h --timestamps TS.txt --out BOXES.txt``: run the SiamEvent tracker."""

from __future__ import annotations

import argparse

from siamevent.cli import add_weights_option, chosen_weights


def parse_box(text: str) -> tuple[float, float, float, float]:
    """``"x,y,w,h"`` -> four floats (argparse type; errors become usage messages)."""
    parts = text.replace(" ", "").split(",")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y,w,h numbers, got {text!r}") from None
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"expected 4 comma-separated values x,y,w,h, got {text!r}")
    return values


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "track",
        help="track one object through an event file or a sequence directory",
        description=(
            "Track the object in the --init box through INPUT (any event file siamevent reads, "
            "or a sequence directory, whose first GT row and timestamps.txt are then the defaults) "
            "and write one x,y,w,h line per timestamp to --out, the first being the init box. "
            "Prints the frame count, seconds and fps."
        ),
    )
    parser.add_argument("input", metavar="INPUT",
                        help="event file, sequence directory, or a live stream: dv://HOST:PORT or camera[:SERIAL]")
    parser.add_argument("--init", type=parse_box, default=None, metavar="x,y,w,h",
                        help="init box, 0-based pixels, top-left corner (default for a sequence: its first GT row)")
    times = parser.add_mutually_exclusive_group()
    times.add_argument("--timestamps", default=None, metavar="TS.txt",
                       help="one time in us per line; the first is the init time")
    times.add_argument("--every-ms", type=float, default=None, metavar="N",
                       help="a box every N ms from the first event (or the first GT row) to the last event")
    parser.add_argument("--out", required=True, metavar="BOXES.txt", help="boxes to write, one x,y,w,h per line")
    parser.add_argument("--config", default="fast", choices=("fast", "paper"), help="tracker preset (default fast)")
    add_weights_option(parser, "the weights shipped for --config")
    parser.add_argument("--backend", default="torch", choices=("torch", "onnx"),
                        help="run the network with PyTorch or onnxruntime (default torch)")
    parser.add_argument("--threads", type=int, default=0, metavar="N",
                        help="threads for the network (default 0: all cores; use 1 on a busy shared machine)")
    parser.add_argument("--tracker-set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of the tracker config, e.g. --tracker-set num_scales=3 "
                             "(repeatable; docs/tracking.md)")
    parser.add_argument("--video", default=None, metavar="OUT.mp4", help="also render the events with the boxes")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on the last line")
    parser.add_argument("--json-lines", action="store_true",
                        help="live input: print {t_us, box, latency_ms, skipped} as JSON per update")
    parser.add_argument("--duration-s", type=float, default=None, metavar="S",
                        help="live input: stop after S seconds (default: at the end of the stream or Ctrl-C)")
    parser.add_argument("--live-reader", choices=["process", "thread"], default=None,
                        help="live input: read the stream in a child process (default: decoding never holds "
                             "the tracker's GIL) or on a thread of the tracking process")
    parser.set_defaults(func=run, output_files=("out", "video"))


def run(args: argparse.Namespace) -> int:
    import json

    from siamevent.cli.track_live import is_live_input, reject_live_options, run_live_input
    from siamevent.tracking.config import parse_tracker_overrides
    from siamevent.pipelines import track_input
    from siamevent.tracking.siamevent_tracker import SiamEventTracker

    overrides = {"backend": args.backend, "num_threads": args.threads,
                 **parse_tracker_overrides(args.tracker_set)}
    weights = chosen_weights(args.weights)
    if is_live_input(args.input):  # dv://HOST:PORT or camera[:SERIAL] (siamevent.live)
        return run_live_input(args, lambda: SiamEventTracker.from_pretrained(args.config, weights, **overrides))
    reject_live_options(args)
    tracker = SiamEventTracker.from_pretrained(args.config, weights, **overrides)
    summary = track_input(
        args.input, args.out, init_box=args.init, timestamps_path=args.timestamps,
        every_ms=args.every_ms, video=args.video, tracker=tracker,
    )
    line = f"{summary['frames']} frames in {summary['seconds']:.3f} s ({summary['fps']} fps) -> {summary['out']}"
    if "success" in summary:
        line += f"; success score {summary['success']:.3f}"
    print(line)
    if "video" in summary:
        print(f"video: {summary['video']}")
    if args.json:
        print(json.dumps(summary))
    return 0
