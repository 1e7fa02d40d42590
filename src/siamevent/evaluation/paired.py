"""Is one evaluation's tracker better than another's on the same sequences? Paired by sequence.

The per-sequence success scores of A and B (two ``results.json`` of ``siamevent evaluate``, or two
trackers of one) are differenced sequence by sequence; the mean difference comes with its standard
error over sequences and a percentile interval from resampling the sequences with replacement
(paired bootstrap, seeded). An interval that holds 0 means these sequences cannot tell A from B.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from siamevent.errors import SiamEventError


@dataclass(frozen=True)
class PairedComparison:
    names: tuple[str, ...]
    a: np.ndarray
    b: np.ndarray
    standard_error: float
    interval: tuple[float, float]
    level: float

    @property
    def differences(self) -> np.ndarray:
        return self.a - self.b

    @property
    def mean_difference(self) -> float:
        return float(self.differences.mean())

    @property
    def wins(self) -> int:
        """Sequences where A scores higher than B."""
        return int((self.differences > 0).sum())

    @property
    def losses(self) -> int:
        return int((self.differences < 0).sum())

    @property
    def resolved(self) -> bool:
        """Whether the interval excludes 0."""
        return self.interval[0] > 0 or self.interval[1] < 0

    def to_dict(self) -> dict:
        return {
            "sequences": {n: {"a": float(a), "b": float(b), "difference": float(a - b)}
                          for n, a, b in zip(self.names, self.a, self.b)},
            "mean_a": float(self.a.mean()), "mean_b": float(self.b.mean()),
            "mean_difference": self.mean_difference, "standard_error": self.standard_error,
            "interval": list(self.interval), "level": self.level, "wins": self.wins, "losses": self.losses,
        }


def read_results(path) -> dict:
    """The ``results.json`` at ``path`` (or in the folder ``path``)."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SiamEventError(f"{path}: not a readable results.json of siamevent evaluate ({exc})") from None


def success_by_sequence(results: dict, tracker: str, one_pass: bool = False, where: str = "results") -> dict:
    """``{sequence: success score}`` of ``tracker`` in ``results``; ``one_pass`` takes a TRE run's
    runs from row 0 (what OPE scores)."""
    trackers = results.get("trackers", {})
    if tracker not in trackers:
        raise SiamEventError(f"{where}: holds no scores of tracker {tracker!r}; it has {sorted(trackers)}")
    entry = trackers[tracker]
    if one_pass:
        if "ope" not in entry:
            raise SiamEventError(f"{where}: --ope needs a TRE evaluation (--protocol tre); this one has no runs "
                                 "from row 0 apart from its scores")
        entry = entry["ope"]
    return {name: float(scores["success_score"]) for name, scores in entry["sequences"].items()}


def paired_comparison(a: dict, b: dict, *, resamples: int = 10_000, seed: int = 0,
                      level: float = 0.95) -> PairedComparison:
    """A against B on the sequences both score (in A's order)."""
    names = tuple(n for n in a if n in b)
    if len(names) < 2:
        raise SiamEventError(f"the two results share {len(names)} sequence(s); a paired comparison needs at least 2")
    if resamples < 1:
        raise SiamEventError(f"--resamples must be at least 1, got {resamples}")
    scores_a = np.array([a[n] for n in names])
    scores_b = np.array([b[n] for n in names])
    diff = scores_a - scores_b
    rng = np.random.default_rng(seed)
    means = diff[rng.integers(0, len(diff), size=(resamples, len(diff)))].mean(axis=1)
    tail = 50.0 * (1.0 - level)
    low, high = np.percentile(means, [tail, 100.0 - tail])
    return PairedComparison(names, scores_a, scores_b, float(diff.std(ddof=1) / np.sqrt(len(diff))),
                            (float(low), float(high)), float(level))


def comparison_table(comparison: PairedComparison, label_a: str = "A", label_b: str = "B") -> str:
    """Per-sequence scores and differences, then the mean difference with its uncertainty."""
    width = max(8, *(len(n) for n in comparison.names))
    lines = [f"{'sequence'.ljust(width)}  {label_a:>7s}  {label_b:>7s}    A - B"]
    for name, a, b in zip(comparison.names, comparison.a, comparison.b):
        lines.append(f"{name.ljust(width)}  {a:7.3f}  {b:7.3f}  {a - b:+7.3f}")
    low, high = comparison.interval
    lines.append(
        f"mean A {comparison.a.mean():.3f}, B {comparison.b.mean():.3f}; A - B = {comparison.mean_difference:+.3f} "
        f"(standard error {comparison.standard_error:.3f}; {100 * comparison.level:g} % bootstrap interval "
        f"{low:+.3f} to {high:+.3f}; A higher on {comparison.wins}, lower on {comparison.losses} of "
        f"{len(comparison.names)})")
    return "\n".join(lines)
