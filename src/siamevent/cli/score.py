"""``siamevent score --results RESULTS --dataset DIR --out OUT``: score result files already written, by any tracker."""

from __future__ import annotations

import argparse

from siamevent.cli.evaluate import add_dataset_options, add_scoring_options


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "score",
        help="score result folders (ours, got10k's, pysot's) against a dataset's GT, without tracking",
        description=(
            "Read each tracker's result files under RESULTS (RESULTS/<tracker>/<sequence>.txt as evaluate, got10k's "
            "ExperimentOTB and pysot write them, or DIR/<tracker>/<sequence>/<sequence>_001.txt as got10k's "
            "GOT-10k experiment writes them; times from _time.txt or times/), score them against the GT of "
            "the dataset and write OUT/results.json, OUT/results.md and the success / precision plots."
        ),
    )
    parser.add_argument("--results", required=True, metavar="RESULTS",
                        help="folder of tracker folders (or one tracker's folder)")
    add_dataset_options(parser, "the GT: a directory of sequence directories, or a benchmark in its own layout "
                                "(OTB, VOT, GOT-10k, ...; --format)")
    parser.add_argument("--out", required=True, metavar="OUT", help="folder for the reports")
    parser.add_argument("--trackers", default=None, metavar="NAMES",
                        help="comma-separated tracker folder names (default: every folder of RESULTS holding results)")
    parser.add_argument("--sequences", default=None, metavar="A,B", help="only these sequences (default: all)")
    parser.add_argument("--box-origin", type=int, choices=(0, 1), default=0,
                        help="the frame of the result boxes: 0-based (default, siamevent's) or 1-based (results "
                             "that got10k or pysot wrote against OTB's 1-based GT)")
    parser.add_argument("--include-first", action="store_true",
                        help="score the first row as written (default: left out)")
    add_scoring_options(parser)
    parser.set_defaults(func=run, output_folders=("out",))


def run(args: argparse.Namespace) -> int:
    import sys

    from siamevent.cli.evaluate import first_row_rule
    from siamevent.evaluation.report import overall_table
    from siamevent.evaluation.score import score_results

    def names(text):
        return [n.strip() for n in text.split(",") if n.strip()] if text else None

    def report_failure(tracker: str, message: str) -> None:
        print(f"siamevent score: {tracker} not scored: {message}", file=sys.stderr)

    result = score_results(
        args.results, args.dataset, args.out, trackers=names(args.trackers), format=args.format, split=args.split,
        polygon_rule=args.polygon_rule, sequences=names(args.sequences), box_origin=args.box_origin,
        first_row=first_row_rule(args), export=args.export, on_failure=report_failure)
    if result.trackers:
        print(overall_table({n: s.overall.scores() for n, s in result.trackers.items()}, result.total_fps))
    print(f"results: {args.out}/results.json, {args.out}/results.md")
    if args.export:
        print(f"got10k layout: {args.out}/got10k/ (report: {args.out}/got10k/performance.json)")
    return 1 if not result.trackers else 0
