"""The live branch of ``siamevent track``: ``dv://HOST:PORT`` and ``camera[:SERIAL]`` inputs (not a subcommand)."""

from __future__ import annotations

import argparse
import json
import sys

from siamevent.errors import TrackingError
from siamevent.live.sources import is_live_input  # re-exported for cli/track.py

__all__ = ["is_live_input", "reject_live_options", "run_live_input"]


def reject_live_options(args: argparse.Namespace) -> None:
    """``--duration-s`` and ``--live-reader`` mean nothing for a file: a one-line error rather than silence."""
    if args.duration_s is not None or args.live_reader is not None:
        raise TrackingError(
            f"{args.input}: --duration-s and --live-reader apply to live inputs "
            "(dv://HOST:PORT, camera[:SERIAL]) only"
        )


def run_live_input(args: argparse.Namespace, make_tracker) -> int:
    """Check the options, load the tracker (``make_tracker()``), connect, track, print the summary."""
    from siamevent.io_utils import check_output_file
    from siamevent.live import require_dv
    from siamevent.live.loop import check_live_output, track_live
    from siamevent.times import every_ms_step_us
    from siamevent.live.sources import parse_live_input

    parse_live_input(args.input)  # a malformed URL fails before the network is loaded
    require_dv()
    if args.timestamps is not None:
        raise TrackingError(f"{args.input}: a live stream takes --every-ms N, not --timestamps")
    if args.video is not None:
        raise TrackingError(f"{args.input}: --video needs the whole recording; it does not apply to a live stream")
    if args.init is None:
        raise TrackingError(f"{args.input}: a live stream has no ground truth; pass --init x,y,w,h")
    if args.every_ms is None:
        raise TrackingError(f"{args.input}: pass --every-ms N, the update interval on the stream's clock")
    every_ms_step_us(args.every_ms)
    check_output_file(args.out, "--out")
    check_live_output(args.out)
    if args.duration_s is not None and not args.duration_s > 0:
        raise TrackingError(f"--duration-s must be positive, got {args.duration_s}")
    # Load the network before connecting: a stream that starts on connection
    # (siamevent replay) would otherwise queue events while the weights load.
    tracker = make_tracker()
    summary = track_live(args.input, args.out, init_box=args.init, every_ms=args.every_ms, tracker=tracker,
                         json_lines=sys.stdout if args.json_lines else None, duration_s=args.duration_s,
                         reader=args.live_reader or "process")
    print(f"{summary['updates']} updates ({summary['skipped']} skipped), latency p50 {summary['latency_p50_ms']} ms "
          f"/ p99 {summary['latency_p99_ms']} ms, {summary['fps']} fps -> {summary['out']} "
          f"(stopped: {summary['stopped']})", flush=True)
    if summary["stopped"] == "end of stream" and args.duration_s is not None:
        # a server that was killed closes its connections too: the end alone cannot say which
        print(f"warning: the stream ended at t = {summary['t_last_us']} us "
              f"({(summary['t_last_us'] - summary['t_first_us']) / 1e6:.3f} s after its first event, "
              f"{summary['wall_s']:.1f} s into the run), before --duration-s {args.duration_s:g}; "
              "a server that stopped or was killed ends a stream the same way", file=sys.stderr)
    if summary["skipped"] and getattr(args, "backend", None) == "torch":
        # onnxruntime needs about half torch's CPU for the fast network (docs/performance.md, "Live tracking")
        print("hint: the tracker fell behind the stream; --backend onnx makes each update cheaper", file=sys.stderr)
    if args.json:
        print(json.dumps(summary), flush=True)
    return 0
