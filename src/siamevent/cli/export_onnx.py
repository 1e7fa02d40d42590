"""``siamevent export-onnx [--config fast] [--weights PATH] --out DIR``: the two branches as ONNX graphs."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "export-onnx",
        help="export the template and search branches to ONNX",
        description=(
            "Write DIR/template.onnx (crop -> template features), DIR/search.onnx (search crops + "
            "template features -> responses) and DIR/model_config.json. The event embedding stays "
            "outside the graphs."
        ),
    )
    parser.add_argument("--config", default="fast", choices=("fast", "paper"), help="preset of the shipped weights (default fast)")
    parser.add_argument("--weights", default=None, metavar="PATH", help="checkpoint (default: the shipped weights)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.set_defaults(func=run, output_folders=("out",))


def run(args: argparse.Namespace) -> int:
    from siamevent.tracking.onnx_backend import export_pretrained

    paths = export_pretrained(args.config, args.weights, args.out)
    for key, path in paths.items():
        print(f"{key}: {path}")
    return 0
