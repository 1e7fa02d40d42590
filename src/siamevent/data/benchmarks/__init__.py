"""Tracking benchmarks read in place, in their own folder layouts (``siamevent evaluate --format``).

Event benchmarks (raw events + GT + absent labels + frame times): ``fe108``, ``fe240hz``,
``visevent``, ``coesot``, ``eventvot``. Frame benchmarks (frames + GT, no events; event
trackers ask for ``siamevent simulate`` first): ``otb``, ``vot``, ``got10k``.
``docs/datasets.md`` gives each layout and the sources it follows.

:func:`open_benchmark` returns :class:`~siamevent.data.benchmarks.base.BenchmarkSequence`
objects, usable wherever the evaluation takes a :class:`~siamevent.data.sequence.Sequence`.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

from siamevent.data.benchmarks.base import BenchmarkError, BenchmarkSequence, first_sequence_folder

FORMATS: tuple[str, ...] = ("fe108", "visevent", "coesot", "fe240hz", "eventvot", "otb", "vot", "got10k")

__all__ = ["FORMATS", "BenchmarkError", "BenchmarkSequence", "Benchmark", "detect_format", "open_benchmark",
           "format_splits"]


def _module(format: str):
    if format not in FORMATS:
        raise BenchmarkError(f"--format {format!r}: unknown; choose one of {', '.join(FORMATS)}")
    return importlib.import_module(f"siamevent.data.benchmarks.{format}")


def format_splits(format: str) -> tuple[str, ...]:
    """The official splits of ``format`` (its split folders / lists); empty where it has none."""
    return _module(format).SPLITS


def _claims(format: str, root: Path) -> bool:
    module = _module(format)
    folder = first_sequence_folder(root, module.SPLITS, module.is_sequence)
    return folder is not None and getattr(module, "claims", lambda _folder: True)(folder)


def detect_format(root) -> str:
    """The one format whose layout ``root`` has; a one-line :class:`BenchmarkError` when none or several do."""
    root = Path(os.fspath(root))
    if not root.is_dir():
        raise BenchmarkError(f"{root}: dataset directory not found")
    candidates = [name for name in FORMATS if _claims(name, root)]
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise BenchmarkError(f"{root}: no known layout (a siamevent dataset of sequence directories, or a "
                             f"benchmark: {', '.join(FORMATS)}); check the path or pass --format")
    raise BenchmarkError(f"{root}: ambiguous layout, it fits {', '.join(candidates)}; pass --format "
                         f"{' or --format '.join(candidates)}")


class Benchmark(list):
    """The sequences of one benchmark split, sorted by name; indexable by position or by name."""

    def __init__(self, root, format: str, split: str | None, sequences):
        super().__init__(sorted(sequences, key=lambda seq: seq.name))
        self.path, self.format, self.split = Path(os.fspath(root)), format, split

    @property
    def names(self) -> list[str]:
        return [seq.name for seq in self]

    def __getitem__(self, key):
        if isinstance(key, str):
            for seq in self:
                if seq.name == key:
                    return seq
            raise BenchmarkError(f"{self.path}: no sequence named {key!r}")
        return super().__getitem__(key)


def open_benchmark(root, format: str | None = None, *, split: str | None = None,
                   polygon_rule: str = "axis") -> Benchmark:
    """The sequences of benchmark ``root`` (a list, sorted by name), read in ``format``'s layout
    (detected when None). ``split`` picks an official split; ``polygon_rule`` converts VOT polygons
    (``siamevent.data.inputs.polygons_to_boxes``)."""
    from siamevent.data.inputs import check_polygon_rule

    check_polygon_rule(polygon_rule)
    root = Path(os.fspath(root))
    format = detect_format(root) if format is None else format
    module = _module(format)
    return Benchmark(root, format, split, module.open_sequences(root, split, polygon_rule=polygon_rule))
