"""``siamevent track INPUT --init x,y,w,h --timestamps TS.txt --out BOXES.txt``: run the SiamEvent tracker."""

from __future__ import annotations

import argparse

from siamevent.cli import add_device_option, add_weights_option, chosen_weights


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
            "a sequence directory, whose first GT row and timestamps.txt are then the defaults, or an "
            "RPG recording folder, events.txt + groundtruth/, with --gt-name) "
            "and write one x,y,w,h line per timestamp to --out, the first being the init box. "
            "Prints the frame count, seconds and fps."
        ),
    )
    parser.add_argument("input", metavar="INPUT",
                        help="event file, sequence directory, RPG recording folder, or a live stream: "
                             "dv://HOST:PORT or camera[:SERIAL]")
    parser.add_argument("--init", type=parse_box, default=None, metavar="x,y,w,h",
                        help="init box, 0-based pixels, top-left corner (default for a sequence: its first GT row); "
                             "siamevent render INPUT --at-s T --out frame.png shows the sensor coordinates")
    parser.add_argument("--select", action="store_true",
                        help="draw the init box with the mouse on the events at the start time (needs a display "
                             "and OpenCV with a GUI; off by default)")
    parser.add_argument("--gt-name", default=None, metavar="NAME",
                        help="RPG recording folder: track object NAME (groundtruth/NAME.txt gives the init box "
                             "and the timestamps)")
    times = parser.add_mutually_exclusive_group()
    times.add_argument("--timestamps", default=None, metavar="TS.txt",
                       help="one time in us per line; the first is the init time")
    times.add_argument("--every-ms", type=float, default=None, metavar="N",
                       help="a box every N ms from the first event (or the first GT row) to the last event")
    start = parser.add_mutually_exclusive_group()
    start.add_argument("--start-s", type=float, default=None, metavar="S",
                       help="--every-ms: start S seconds after the first event (the init box is the box then)")
    start.add_argument("--start-us", type=int, default=None, metavar="T",
                       help="--every-ms: start at the absolute time T us of the file's clock")
    end = parser.add_mutually_exclusive_group()
    end.add_argument("--end-s", type=float, default=None, metavar="S",
                     help="--every-ms: end S seconds after the first event (default: the last event)")
    end.add_argument("--end-us", type=int, default=None, metavar="T",
                     help="--every-ms: end at the absolute time T us")
    parser.add_argument("--out", required=True, metavar="BOXES.txt", help="boxes to write, one x,y,w,h per line")
    parser.add_argument("--with-times", action="store_true",
                        help="write t_us,x,y,w,h rows to --out (with a '# t_us,x,y,w,h' header)")
    parser.add_argument("--with-confidence", action="store_true",
                        help="add the tracker's confidence (0-1, nan where it has none) as the last column of --out")
    parser.add_argument("--config", default="fast", choices=("fast", "paper"), help="tracker preset (default fast)")
    add_weights_option(parser, "the weights shipped for --config")
    parser.add_argument("--backend", default="torch", choices=("torch", "onnx"),
                        help="run the network with PyTorch or onnxruntime (default torch)")
    add_device_option(parser, "the network")
    parser.add_argument("--threads", type=int, default=0, metavar="N",
                        help="threads for the network (default 0: all cores; use 1 on a busy shared machine)")
    parser.add_argument("--tracker-set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of the tracker config, e.g. --tracker-set num_scales=3 "
                             "(repeatable; docs/tracking.md)")
    parser.add_argument("--video", default=None, metavar="OUT.mp4",
                        help="also render the events with the boxes (H.264 .mp4, or .gif)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on the last line")
    parser.add_argument("--json-lines", action="store_true",
                        help="print {t_us, box, confidence, state} as JSON per box (live input: also "
                             "latency_ms and skipped, as each update is made)")
    parser.add_argument("--duration-s", type=float, default=None, metavar="S",
                        help="live input: stop after S seconds (default: at the end of the stream or Ctrl-C)")
    parser.add_argument("--live-reader", choices=["process", "thread"], default=None,
                        help="live input: read the stream in a child process (default: decoding never holds "
                             "the tracker's GIL) or on a thread of the tracking process")
    parser.set_defaults(func=run, output_files=("out", "video"))


def run(args: argparse.Namespace) -> int:
    import json
    import sys

    from siamevent.cli.track_live import is_live_input, reject_live_options, run_live_input
    from siamevent.errors import TrackingError
    from siamevent.data.box_files import BoxColumns
    from siamevent.pipelines import TimeSpan, track_input
    from siamevent.tracking.config import parse_tracker_overrides
    from siamevent.tracking.siamevent_tracker import SiamEventTracker

    overrides = {"backend": args.backend, "num_threads": args.threads,
                 **parse_tracker_overrides(args.tracker_set)}
    weights = chosen_weights(args.weights)
    device = tracker_device(args.device, args.backend)

    def make_tracker():
        return SiamEventTracker.from_pretrained(args.config, weights, device, **overrides)

    span = TimeSpan(args.start_s, args.start_us, args.end_s, args.end_us)
    if is_live_input(args.input):  # dv://HOST:PORT or camera[:SERIAL] (siamevent.live)
        used = [flag for flag, value in (("--select", args.select), ("--gt-name", args.gt_name),
                                         ("--with-times", args.with_times), ("--with-confidence", args.with_confidence),
                                         ("--start-s/--end-s", span.given)) if value]
        if used:
            raise TrackingError(f"{args.input}: {', '.join(used)} apply to files, not to a live stream")
        return run_live_input(args, make_tracker)
    reject_live_options(args)
    if args.select and args.init is not None:
        raise TrackingError("give either --init x,y,w,h or --select, not both")
    from functools import partial

    from siamevent.tracking.sensor_view import select_box

    # the box is drawn on the events of the 33 ms before the start, as render --at-s shows them
    select_init = partial(select_box, window_us=33_333) if args.select else None
    summary = track_input(
        args.input, args.out, init_box=args.init, timestamps_path=args.timestamps,
        every_ms=args.every_ms, video=args.video, tracker=make_tracker(), span=span, gt_name=args.gt_name,
        box_columns=BoxColumns(args.with_times, args.with_confidence), select_init=select_init,
        json_lines=sys.stdout if args.json_lines else None,
    )
    line = f"{summary['frames']} frames in {summary['seconds']:.3f} s ({summary['fps']} fps) -> {summary['out']}"
    if "success" in summary:
        line += f"; {success_phrase(summary['success'])}"
    states = summary["states"]
    if states["uncertain"] or states["lost"]:
        line += f"; {states['uncertain']} uncertain, {states['lost']} lost"
    print(line)
    if "video" in summary:
        print(f"video: {summary['video']}")
    if args.json:
        print(json.dumps(summary))
    return 0


def success_phrase(success: float) -> str:
    """What the success score is, for a reader who has not read the OTB paper."""
    return (f"success score {success:.3f} (OTB success AUC against the ground truth: the mean, over IoU "
            "thresholds 0-1, of the fraction of boxes that overlap it more; 0-1, higher is better)")


def tracker_device(device: str, backend: str) -> str:
    """``--device`` for the tracker, checked now (``cuda`` without a GPU fails before the weights load);
    onnxruntime runs here on the CPU, so ``cuda`` with it is refused."""
    from siamevent.devices import choose_device
    from siamevent.errors import TrackingError

    if backend == "onnx":
        if device == "cuda":
            raise TrackingError("--backend onnx runs on the CPU here; use --backend torch with --device cuda")
        return "cpu"
    choose_device(device)
    return device
