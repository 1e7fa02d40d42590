"""One exception hierarchy, rooted at :class:`SiamEventError`.

Every message names the file (when there is one), the field or value at fault,
and what to do about it. The CLI catches ``SiamEventError`` and prints one line.
"""

from __future__ import annotations

import os

#: quoted input (a bad line, a bad value) is cut to this many characters, so one
#: 30 KB line in a file cannot turn an error into a 30 KB message
QUOTE_LIMIT = 80


def quote(text, limit: int = QUOTE_LIMIT) -> str:
    """``repr(text)``, shortened to about ``limit`` characters with an ellipsis and the full length."""
    text = str(text)
    if len(text) <= limit:
        return repr(text)
    return f"{text[:limit]!r}... ({len(text):,} characters)"


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill PID``, ``pkill -f``), raised in the main thread as Ctrl-C raises
    KeyboardInterrupt, so that the same clean-up runs: a training run's data-loader workers stop
    with it instead of living on as orphans (each holding a copy of the training events), and
    partial outputs are removed. A run whose data-loader worker was terminated ends with it.

    ``under_way`` is set once one is raised: a process is terminated once, so the signals that
    follow (``pkill -f`` reaches the trainer and its worker in either order) are not raised again
    inside the clean-up, where a destructor would print and swallow them."""

    under_way = False

    def __init__(self, *args):
        super().__init__(*args)
        Terminated.under_way = True


class SiamEventError(Exception):
    """Base class of every error siamevent raises on purpose."""


class EventFormatError(SiamEventError):
    """A file cannot be decoded: missing, empty, truncated, wrong magic, unknown extension."""

    def __init__(self, path: str | os.PathLike | None, problem: str):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)


class EventValidationError(SiamEventError):
    """Decoded events break an invariant: unsorted, out of sensor, non-finite."""

    def __init__(self, problem: str, source: str | os.PathLike | None = None):
        self.source = None if source is None else os.fspath(source)
        self.problem = problem
        super().__init__(f"{self.source}: {problem}" if self.source else problem)


class ConfigError(SiamEventError):
    """A config has an unknown key, a wrong type or an impossible value."""


class CheckpointError(SiamEventError):
    """A checkpoint is corrupt, truncated or does not match the model it is loaded into."""


class SequenceError(SiamEventError):
    """A sequence directory or video input is malformed (GT rows, timestamps, frames)."""


class SimulationError(SiamEventError):
    """The simulator was fed frames it cannot use (size change, time going backwards)."""


class TrackingError(SiamEventError):
    """The tracker was called in a way that has no sensible answer (e.g. time going backwards)."""


class TrainingDivergedError(SiamEventError):
    """The training loss stopped being finite; the last good checkpoint is kept."""


class TrainingError(SiamEventError):
    """Training cannot go on (e.g. its data loader hung); the last checkpoint is kept for --resume."""
