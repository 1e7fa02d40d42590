"""``siamevent replay FILE --port P [--host 127.0.0.1] [--speed 1.0] [--loop] [--clients N] [--once]``: serve a recording as a DV stream."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "replay",
        help="serve an event file as a DV network event stream, paced in real time",
        description=(
            "Serve FILE (any event file siamevent reads, or a sequence directory) on dv://HOST:PORT as a "
            "DV network event stream with the file's sensor size, paced in real time (x --speed). "
            "Waits for a client that stays connected before sending (a port probe starts nothing), "
            "and starts over for the next client if every client leaves before the end. Prints a summary when the file ends (or on "
            "Ctrl-C / SIGTERM). Clients read it with dv-processing (dv.io.NetworkReader) "
            "or siamevent track dv://HOST:PORT."
        ),
    )
    parser.add_argument("input", metavar="FILE", help="event file or sequence directory")
    parser.add_argument("--port", type=int, required=True, metavar="P", help="TCP port to listen on")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed factor (default 1.0: real time)")
    parser.add_argument("--loop", action="store_true", help="start again at the end of the file, time still increasing")
    parser.add_argument("--clients", type=int, default=1, metavar="N",
                        help="wait for N clients before starting (default 1)")
    parser.add_argument("--once", action="store_true",
                        help="stop when every client has left, instead of waiting for the next one")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on the last line")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    from siamevent.live.replay import serve_recording

    def listening(info: dict) -> None:
        # tests and scripts wait for this line before they connect
        waiting = "a client" if args.clients == 1 else f"{args.clients} clients"
        print(f"serving {args.input} ({info['width']}x{info['height']}) on {info['url']}; waiting for {waiting}",
              flush=True)

    summary = serve_recording(args.input, args.port, host=args.host, speed=args.speed, loop=args.loop,
                              on_listening=listening, clients=args.clients, once=args.once)
    print(f"sent {summary['events']} events in {summary['packets']} packets, {summary['passes']} pass(es), "
          f"{summary['seconds']:.3f} s; send lag p99 {summary['send_lag_p99_ms']} ms "
          f"(stopped: {summary['stopped']})")
    if args.json:
        print(json.dumps(summary))
    return 0
