"""``siamevent compare RESULTS_A RESULTS_B``: is tracker A better than B on the same sequences?"""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "compare",
        help="paired comparison of two evaluations' success scores, with a bootstrap interval",
        description=(
            "Difference the per-sequence success scores of two runs of 'siamevent evaluate' (their "
            "results.json, or their --out folders), print them per sequence, their mean with its standard "
            "error, a bootstrap interval over sequences (seeded) and how many sequences each side wins. An "
            "interval that holds 0 means these sequences cannot tell the two apart."
        ),
    )
    parser.add_argument("a", metavar="RESULTS_A", help="results.json (or evaluate --out folder) of tracker A")
    parser.add_argument("b", metavar="RESULTS_B", help="results.json (or evaluate --out folder) of tracker B")
    parser.add_argument("--tracker", default="siamevent", metavar="NAME",
                        help="tracker A's name in its results (default siamevent)")
    parser.add_argument("--tracker-b", default=None, metavar="NAME",
                        help="tracker B's name in its results (default: --tracker); A and B may be one file")
    parser.add_argument("--ope", action="store_true", help="of TRE evaluations, compare their runs from row 0 only")
    parser.add_argument("--resamples", type=int, default=10_000, metavar="N", help="bootstrap resamples (default 10000)")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print the comparison as one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    from siamevent.evaluation.paired import comparison_table, paired_comparison, read_results, success_by_sequence

    a = success_by_sequence(read_results(args.a), args.tracker, args.ope, where=args.a)
    b = success_by_sequence(read_results(args.b), args.tracker_b or args.tracker, args.ope, where=args.b)
    comparison = paired_comparison(a, b, resamples=args.resamples, seed=args.seed)
    print(json.dumps(comparison.to_dict()) if args.json else comparison_table(comparison))
    return 0
