"""The ``siamevent`` command: a thin layer over the library API.

Each subcommand lives in its own module under ``siamevent.cli`` and exposes
``register(subparsers)``, which adds its parser and sets ``func``. Command
modules import the heavy library parts inside their run functions, so
``siamevent --help`` and ``siamevent info`` stay fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from siamevent import __version__
from siamevent.errors import SiamEventError

COMMAND_MODULES = (
    "info",
    "convert",
    "simulate",
    "train",
    "track",
    "demo",
    "render",
    "export_onnx",
    "evaluate",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="siamevent",
        description="Event-camera object tracking with Siamese networks (SiamEvent).",
    )
    parser.add_argument("--version", action="version", version=f"siamevent {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"siamevent.cli.{name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except SiamEventError as exc:
        print(f"siamevent {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"siamevent {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
