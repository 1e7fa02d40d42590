"""``siamevent convert IN OUT``: rewrite an event file as .h5/.hdf5/.npz/.txt/.csv, keeping every event."""

from __future__ import annotations

from siamevent.cli.info import add_read_options, one_line_warnings, read_options


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "convert", help="convert an event file to another format",
        description="Convert between event formats. The output format follows OUT's extension "
        "(.h5/.hdf5 canonical HDF5, .npz, .txt/.csv as 't[s] x y p').",
    )
    parser.add_argument("input", help="event file or sequence directory to read")
    parser.add_argument("output", help="file to write (.h5 .hdf5 .npz .txt .csv)")
    add_read_options(parser)
    parser.set_defaults(func=run, output_files=("output",))


def run(args) -> int:
    from siamevent.events.io import convert_events
    from siamevent.io_utils import check_output_file

    check_output_file(args.output, "OUT")  # before reading a file of hours, not after
    with one_line_warnings("convert"):
        written = convert_events(args.input, args.output, **read_options(args))
    print(f"wrote {written['num_events']:,} events ({written['width']} x {written['height']}) to {written['path']}")
    return 0
