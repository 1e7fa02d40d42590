"""``siamevent info PATH [--json]``: count, sensor size, time span, polarity and rate of an event file."""

from __future__ import annotations

import contextlib
import json
import sys
import warnings


def add_read_options(parser) -> None:
    """Options that tell a reader what the file cannot: text layout, sensor size, sorting."""
    parser.add_argument("--columns", help="text column order, e.g. 't,x,y,p' (default) or 'x,y,p,t'; '_' skips a column")
    parser.add_argument("--t-unit", choices=("s", "ms", "us", "ns"), help="text time unit (default s)")
    parser.add_argument("--width", type=int, help="sensor width in pixels (overrides the file)")
    parser.add_argument("--height", type=int, help="sensor height in pixels (overrides the file)")
    parser.add_argument("--sort", action="store_true", help="sort unsorted timestamps (with a warning) instead of failing")


def read_options(args) -> dict:
    return {"columns": args.columns, "t_unit": args.t_unit, "width": args.width, "height": args.height, "sort": args.sort}


@contextlib.contextmanager
def one_line_warnings(command: str):
    """Print reader warnings (truncated file, sorted timestamps) as one stderr line each."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"siamevent {command}: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def format_rate(rate_hz: float | None) -> str:
    if rate_hz is None:
        return "n/a (zero duration)"
    for scale, unit in ((1e6, "Mev/s"), (1e3, "kev/s")):
        if rate_hz >= scale:
            return f"{rate_hz / scale:,.2f} {unit}"
    return f"{rate_hz:,.2f} ev/s"


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "info", help="summarise an event file or sequence directory",
        description="Print event count, sensor size, first/last timestamp, duration, positives and event rate.",
    )
    parser.add_argument("path", help="event file (.aedat4 .aedat .raw .dat .es .h5 .hdf5 .txt .csv .npz .npy) or sequence directory")
    parser.add_argument("--json", action="store_true", help="print one JSON object (the last line of stdout)")
    add_read_options(parser)
    parser.set_defaults(func=run)


def format_info(info: dict) -> str:
    n = info["num_events"]
    lines = [
        f"file:        {info['path']}",
        f"format:      {info['format']}",
        f"events:      {n:,}",
        f"sensor:      {info['width']} x {info['height']}",
    ]
    if n:
        lines += [
            f"first t:     {info['t_first_us']} us",
            f"last t:      {info['t_last_us']} us",
            f"duration:    {info['duration_us'] / 1e6:.6f} s",
            f"positives:   {info['num_positive']:,} ({100 * info['num_positive'] / n:.1f}%)",
            f"event rate:  {format_rate(info['event_rate_hz'])}",
        ]
    if "rpg_objects" in info:
        lines.append(f"objects:     {', '.join(info['rpg_objects']) or 'none'} (RPG groundtruth/; "
                     "siamevent track FOLDER --gt-name NAME)")
    return "\n".join(lines)


def run(args) -> int:
    from siamevent.data.rpg import RPG_EVENTS_FILE, RPG_SENSOR_SIZE, is_rpg_recording, rpg_objects
    from siamevent.events.io import describe_events

    options = read_options(args)
    path, objects = args.path, None
    if is_rpg_recording(args.path):  # events.txt + groundtruth/: summarise the events, name the objects
        path, objects = f"{args.path.rstrip('/')}/{RPG_EVENTS_FILE}", list(rpg_objects(args.path))
        options["width"] = options["width"] or RPG_SENSOR_SIZE[0]
        options["height"] = options["height"] or RPG_SENSOR_SIZE[1]
    with one_line_warnings("info"):
        info = describe_events(path, **options)
    if objects is not None:
        info["rpg_objects"] = objects
    print(json.dumps(info) if args.json else format_info(info))
    return 0
