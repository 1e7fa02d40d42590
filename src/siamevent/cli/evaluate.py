"""``siamevent evaluate --dataset DIR --trackers a,b --out OUT``: run and score trackers on a dataset."""

from __future__ import annotations

import argparse

from siamevent.cli import add_device_option, add_weights_option, chosen_weights

#: kept literal so `siamevent --help` does not import the readers
BENCHMARK_FORMATS = ("fe108", "visevent", "coesot", "fe240hz", "eventvot", "otb", "vot", "got10k")
POLYGON_RULES = ("axis", "area")


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "evaluate",
        help="run trackers on every sequence of a dataset and score them",
        description=(
            "Run each tracker on each sequence directory under DIR and write got10k-style result "
            "files OUT/<tracker>/<sequence>.txt and _time.txt, OUT/results.json, OUT/results.md "
            "and the success / precision plots."
        ),
    )
    add_dataset_options(parser, "directory of sequence directories, or a benchmark in its own layout (--format)")
    parser.add_argument("--trackers", required=True, metavar="NAMES",
                        help="comma-separated tracker names (siamevent, siamfc, siamfc-blur8, siamfc-blur16, "
                        "mitrokhin, csrt, kcf, csrt-frames, kcf-frames), a Tracker class of your own as "
                        "module:Class, or a name of the siamevent.trackers entry-point group")
    parser.add_argument("--out", required=True, metavar="OUT", help="output directory")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="parallel worker processes over sequences (default 2)")
    parser.add_argument("--sequences", default=None, metavar="A,B", help="only these sequences (default: all)")
    parser.add_argument("--streaming", action="store_true",
                        help="also run the latency-aware streaming evaluation and report it beside the offline one")
    parser.add_argument("--speed-factor", type=float, default=1.0, metavar="F",
                        help="streaming: multiply measured compute times by F (default 1)")
    parser.add_argument("--include-first", action="store_true",
                        help="score the first (init) frame too, as OTB does (default: excluded, as GOT-10k)")
    add_weights_option(parser, "the shipped weights of the siamevent tracker")
    add_device_option(parser, "the siamevent tracker's network")
    parser.add_argument("--tracker-set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of the siamevent tracker's config, e.g. "
                             "--tracker-set num_scales=3 (repeatable; docs/tracking.md)")
    parser.add_argument("--siamfc-weights", default=None, metavar="PATH",
                        help="checkpoint for the siamfc* trackers (default: the shipped weights/siamfc/model.pt)")
    parser.add_argument("--protocol", choices=("ope", "tre", "sre"), default="ope",
                        help="OTB's one-pass evaluation (default); its temporal robustness evaluation, a run "
                             "from the start of each of --segments parts of every sequence (tre); or its "
                             "spatial robustness evaluation, twelve runs from shifted and scaled init boxes (sre)")
    parser.add_argument("--segments", type=int, default=None, metavar="N",
                        help="TRE: parts per sequence (default 20, OTB's)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the results of another evaluation in OUT (default: resume them when "
                             "OUT/evaluate_settings.json matches this run's settings, refuse otherwise)")
    add_scoring_options(parser)
    parser.add_argument("--shard", default=None, metavar="K/N",
                        help="run only shard K (from 0) of N: every N-th sequence of the sorted list from the "
                             "K-th, for a job array; shards may run at once into the same OUT, and the same "
                             "command without --shard then reuses their results and writes results.json")
    parser.set_defaults(func=run, output_folders=("out",))


def add_dataset_options(parser, dataset_help: str) -> None:
    """``--dataset DIR`` and how to read it: the options ``evaluate`` and ``score`` share."""
    parser.add_argument("--dataset", required=True, metavar="DIR", help=dataset_help)
    parser.add_argument("--format", default=None, choices=BENCHMARK_FORMATS, metavar="FORMAT",
                        help="read DIR as this benchmark's own layout: " + ", ".join(BENCHMARK_FORMATS)
                        + " (default: a directory of sequence directories, else the benchmark layout DIR has; "
                        "docs/datasets.md)")
    parser.add_argument("--split", default=None, metavar="NAME",
                        help="only this split: a benchmark's official one (train, test, ...), or one named in "
                             "DIR/splits.json")
    parser.add_argument("--polygon-rule", choices=POLYGON_RULES, default="axis",
                        help="how VOT polygon GT becomes a box: its axis-aligned bounding box (default) or "
                             "got10k's area-preserving box (area)")


def add_scoring_options(parser) -> None:
    """The scoring and export options ``evaluate`` and ``score`` share."""
    parser.add_argument("--first-row", choices=("skip", "gt"), default=None,
                        help="the first (init) row: left out of the scores (skip, the default) or scored as the "
                             "GT box (gt: got10k's ExperimentOTB rule)")
    parser.add_argument("--export", choices=("got10k",), default=None,
                        help="also write the results in got10k's OTB layout under OUT/got10k/ (1-based boxes, "
                             "times/, performance.json), read unchanged by got10k's and pysot's toolkits")


def first_row_rule(args) -> str:
    """``--first-row``, or ``--include-first``'s rule (the first row as written)."""
    from siamevent.errors import SiamEventError

    if args.first_row is not None and args.include_first:
        raise SiamEventError("--include-first and --first-row both say what to do with the first row; give one")
    return args.first_row or ("keep" if args.include_first else "skip")


def run(args: argparse.Namespace) -> int:
    import sys

    from siamevent.devices import choose_device
    from siamevent.errors import SiamEventError
    from siamevent.evaluation.experiment import run_experiment
    from siamevent.evaluation.protocol import OTB_TRE_SEGMENTS, Protocol
    from siamevent.evaluation.registry import parse_tracker_names
    from siamevent.evaluation.report import overall_table
    from siamevent.evaluation.streaming import StreamingOptions
    from siamevent.shards import Shard
    from siamevent.tracking.config import parse_tracker_overrides

    names = parse_tracker_names(args.trackers)
    if args.segments is not None and args.protocol != "tre":
        raise SiamEventError(f"--segments cuts sequences for --protocol tre; --protocol {args.protocol} has none")
    protocol = Protocol(args.protocol, OTB_TRE_SEGMENTS if args.segments is None else args.segments)
    if args.workers < 1:
        raise SiamEventError(f"--workers must be at least 1, got {args.workers}")
    options = {"siamevent": parse_tracker_overrides(args.tracker_set)}
    if args.weights:
        options["siamevent"]["weights"] = chosen_weights(args.weights)
    if choose_device(args.device).type == "cuda":  # CPU runs keep the settings (and the resume) of before
        options["siamevent"]["device"] = "cuda"
    if args.siamfc_weights:
        for name in ("siamfc", "siamfc-blur8", "siamfc-blur16"):
            options[name] = {"weights": args.siamfc_weights}
    sequences = [s.strip() for s in args.sequences.split(",") if s.strip()] if args.sequences else None
    shard = Shard.parse(args.shard) if args.shard else None
    streaming = StreamingOptions(speed_factor=args.speed_factor)  # checked with or without --streaming

    def report_failure(tracker: str, message: str) -> None:
        print(f"siamevent evaluate: {tracker} failed: {message}", file=sys.stderr)

    result = run_experiment(
        args.dataset, names, args.out, workers=args.workers, sequences=sequences,
        streaming=streaming if args.streaming else None,
        tracker_options=options, first_row=first_row_rule(args), protocol=protocol, shard=shard, export=args.export,
        progress=sys.stderr.isatty(), on_failure=report_failure, overwrite=args.overwrite,
        format=args.format, split=args.split, polygon_rule=args.polygon_rule,
        on_resume=lambda count: print(f"resuming {args.out}: {count} result(s) of the interrupted run reused",
                                      file=sys.stderr),
    )
    if shard is not None and not result.trackers and not result.failures:
        return 0  # a shard with no sequence (more shards than sequences): said in a warning
    if result.trackers:
        if args.protocol == "tre":
            print(f"TRE, {protocol.segments} segments per sequence:")
        elif args.protocol == "sre":
            print("SRE, twelve perturbed init boxes per sequence:")
        print(overall_table({n: s.overall.scores() for n, s in result.trackers.items()}, result.total_fps))
        streamed = {n: s.overall_streaming.scores() for n, s in result.trackers.items() if s.streaming}
        if streamed:
            print("\nstreaming:")
            print(overall_table(streamed))
    where = f"{args.out}/shards/{shard.label}" if shard is not None else args.out
    print(f"results: {where}/results.json, {where}/results.md")
    if args.export:
        print(f"got10k layout: {args.out}/got10k/ (report: {args.out}/got10k/performance.json)")
    return 1 if not result.trackers else 0
