"""``--shard K/N``: a deterministic part of a list of names, so a job array spreads a benchmark
over machines (SLURM: ``--shard $SLURM_ARRAY_TASK_ID/N``). Shard K takes every N-th name of
the sorted list, starting at the K-th (K from 0), so the N shards cover each name once."""

from __future__ import annotations

from dataclasses import dataclass

from siamevent.errors import ConfigError


@dataclass(frozen=True)
class Shard:
    index: int
    count: int

    def __post_init__(self):
        if self.count < 1 or not 0 <= self.index < self.count:
            raise ConfigError(f"--shard {self.index}/{self.count}: K/N needs N >= 1 and 0 <= K < N")

    @classmethod
    def parse(cls, text: str) -> "Shard":
        index, slash, count = text.partition("/")
        try:
            return cls(int(index), int(count))
        except ValueError:
            raise ConfigError(f"--shard {text}: expected K/N, e.g. 0/8 (K counts from 0)") from None

    @property
    def label(self) -> str:
        """``K-of-N``, for file names."""
        return f"{self.index}-of-{self.count}"

    def select(self, names) -> list[str]:
        return sorted(names)[self.index::self.count]
