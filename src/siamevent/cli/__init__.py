"""The ``siamevent`` command: a thin layer over the library API.

Each subcommand lives in its own module under ``siamevent.cli`` and exposes
``register(subparsers)``, which adds its parser and sets ``func``. Command
modules import the heavy library parts inside their run functions, so
``siamevent --help`` and ``siamevent info`` stay fast.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import re
import signal
import sys
import threading
import warnings
from pathlib import Path

from siamevent import __version__
from siamevent.errors import SiamEventError, Terminated
from siamevent.io_utils import made_folders_removed_on_failure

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
    "score",
    "compare",
    "replay",
)


class ArgumentParser(argparse.ArgumentParser):
    """argparse, with usage errors cut to one short line (argparse quotes the whole bad value)."""

    def error(self, message: str):
        one_line = " ".join(str(message).split())
        if len(one_line) > MAX_MESSAGE_CHARS:
            one_line = one_line[:MAX_MESSAGE_CHARS] + "..."
        super().error(one_line)


def add_weights_option(parser: argparse.ArgumentParser, default_help: str) -> None:
    """``--weights PATH``, repeatable: several checkpoints track as one ensemble (docs/tracking.md)."""
    parser.add_argument("--weights", action="append", default=None, metavar="PATH",
                        help=f"checkpoint to use (default: {default_help}); repeat it to search with "
                             "several checkpoints as one ensemble")


def add_device_option(parser: argparse.ArgumentParser, what: str, default: str | None = "auto",
                      default_help: str = "auto") -> None:
    """``--device {auto,cpu,cuda}`` (:func:`siamevent.devices.choose_device`)."""
    from siamevent.devices import DEVICE_CHOICES

    parser.add_argument("--device", default=default, choices=DEVICE_CHOICES,
                        help=f"where {what} runs: auto (CUDA when a GPU is visible, else the CPU), "
                             f"cpu, or cuda (an error without a GPU); default: {default_help}")


def chosen_weights(values: list[str] | None):
    """``--weights`` as ``from_pretrained`` takes it: None, one path, or a list for an ensemble."""
    if not values:
        return None
    return values[0] if len(values) == 1 else list(values)


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="siamevent",
        description="Event-camera object tracking with Siamese networks (SiamEvent).",
    )
    parser.add_argument("--version", action="version", version=f"siamevent {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"siamevent.cli.{name}").register(subparsers)
    return parser


def join_negative_values(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """``--init -10,-10,20,20`` -> ``--init=-10,-10,20,20``.

    argparse reads a token that starts with ``-`` and is not a plain negative number
    as an option, so a box with negative corners would be "expected one argument".
    A value-taking option followed by a token that starts like a negative number is
    joined to it with ``=``, which argparse always reads as the option's value.
    """
    subparsers = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    command = next((token for token in argv if not token.startswith("-")), None)
    target = subparsers.choices.get(command) if subparsers is not None and command else None
    if target is None:
        return list(argv)
    takes_value = {
        option for action in target._actions if action.nargs != 0 for option in action.option_strings
    }
    out: list[str] = []
    index = 0
    while index < len(argv):
        token = argv[index]
        following = argv[index + 1] if index + 1 < len(argv) else None
        if token in takes_value and following is not None and NEGATIVE_VALUE.match(following):
            out.append(f"{token}={following}")
            index += 2
            continue
        out.append(token)
        index += 1
    return out


NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)
CLI_HINT = re.compile(r"\s*\(CLI: (--[a-z][a-z0-9-]*)[^)]*\)")
#: an error line longer than this is cut: one line on the terminal, whatever a library said
MAX_MESSAGE_CHARS = 600


def command_options(parser: argparse.ArgumentParser) -> dict[str, set[str]]:
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {name: set(sub._option_string_actions) for name, sub in subparsers.choices.items()}


def fit_message(message: str, command: str, options: dict[str, set[str]]) -> str:
    """One line, advising only flags that ``command`` has.

    Library errors name the flag of the fix as ``(CLI: --flag)``. Where this command
    lacks it, the hint points at the command that has it (``convert`` first, which
    can rewrite the file once), or is dropped.
    """

    def replace(match: re.Match) -> str:
        flag = match.group(1)
        if flag in options.get(command, set()):
            return match.group(0)
        if flag in options.get("convert", set()):
            return f" (this command has no {flag}; fix the file once with: siamevent convert IN OUT.h5 {flag} ...)"
        return ""

    one_line = " ".join(CLI_HINT.sub(replace, str(message)).split())
    if len(one_line) > MAX_MESSAGE_CHARS:
        one_line = one_line[:MAX_MESSAGE_CHARS] + "..."
    return one_line


def os_error_message(exc: OSError) -> str:
    """``[Errno 13] Permission denied: 'x'`` -> ``x: permission denied; ...``."""
    where = exc.filename if exc.filename is not None else "a file"
    reason = (exc.strerror or str(exc)).lower()
    return f"{where}: {reason}; check the path exists and is writable (or choose another path)"


@contextlib.contextmanager
def warnings_as_one_line(command: str):
    """Warnings print as ``siamevent CMD: warning: ...``, one line, not Python's two.

    ``formatwarning`` is replaced rather than ``showwarning``, so code that records
    warnings (``warnings.catch_warnings(record=True)``, pytest) still receives them.
    """
    original = warnings.formatwarning

    def format_one_line(message, category, filename, lineno, line=None):
        return f"siamevent {command}: warning: {' '.join(str(message).split())[:MAX_MESSAGE_CHARS]}\n"

    warnings.formatwarning = format_one_line
    try:
        yield
    finally:
        warnings.formatwarning = original


def _ignore_signal(signum, frame):
    pass


@contextlib.contextmanager
def sigterm_as_interrupt():
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread (main() called by a library)
        return
    owner = os.getpid()
    child_handler = []

    def handle(signum, frame):
        if os.getpid() != owner:
            # A forked child (a DataLoader worker) inherited this handler: end as SIGTERM ends it.
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        # The workers end with the run, some by this same signal (`pkill -f` matches them too);
        # torch's SIGCHLD handler would report each death as an error while the loader shuts
        # down ("Exception ignored ... DataLoader worker is killed by signal: Terminated").
        # A Python no-op, not SIG_DFL: a SIGCHLD that arrived with this SIGTERM is still pending
        # for Python, which reports a pending signal whose handler became SIG_DFL as
        # "OSError: Signal 17 ignored due to race condition", with a traceback.
        if not child_handler:
            child_handler.append(signal.signal(signal.SIGCHLD, _ignore_signal))
        if not Terminated.under_way:
            raise Terminated()

    Terminated.under_way = False
    previous = signal.signal(signal.SIGTERM, handle)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        if child_handler:
            signal.signal(signal.SIGCHLD, child_handler[0])


def output_folders(args: argparse.Namespace) -> list[Path]:
    """The folders a command may create for its outputs: those holding its output files
    (``set_defaults(output_files=...)``) and its output folders (``output_folders=...``)."""
    files = [getattr(args, name) for name in getattr(args, "output_files", ())]
    folders = [getattr(args, name) for name in getattr(args, "output_folders", ())]
    return [Path(path).parent for path in files if path] + [Path(path) for path in folders if path]


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(join_negative_values(parser, argv))
    except SystemExit as exc:  # usage errors and --help; main() returns codes, never exits
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    command = args.command

    def fail(message: str, code: int = 1) -> int:
        print(f"siamevent {command}: error: {fit_message(message, command, command_options(parser))}",
              file=sys.stderr)
        return code

    try:
        with warnings_as_one_line(command), sigterm_as_interrupt(), \
                made_folders_removed_on_failure(output_folders(args)):
            return int(args.func(args) or 0)
    except BrokenPipeError:
        # The reader went away (`siamevent info F | head`). The Python docs' recipe: point
        # stdout at devnull so the interpreter's final flush does not raise again, exit quietly.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a writer killed by a closed pipe
    except SiamEventError as exc:
        return fail(str(exc))
    except KeyboardInterrupt as exc:
        if isinstance(exc, Terminated):
            print(f"siamevent {command}: terminated", file=sys.stderr)
            return 128 + signal.SIGTERM
        print(f"siamevent {command}: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        return fail("out of memory; give a shorter time span or a smaller input")
    except OSError as exc:
        return fail(os_error_message(exc))
    except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, never a traceback
        if os.environ.get("SIAMEVENT_TRACEBACK"):
            raise
        return fail(
            f"unexpected {type(exc).__name__}: {exc} (this is a siamevent bug; "
            "rerun with SIAMEVENT_TRACEBACK=1 for the traceback and report it)"
        )


if __name__ == "__main__":
    sys.exit(main())
