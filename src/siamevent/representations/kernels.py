"""Temporal kernels shared by the torch modules and the numba fast path (no torch here).

The EST's value layer is a function k(u) of the time offset u = t_norm - t_n
between an event and bin centre t_n. With t_norm and t_n both in [0, 1], only
u in [-1, 1] is ever evaluated, so a learned kernel can be tabulated on that
interval once and interpolated per event.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from siamevent.errors import ConfigError


def trilinear_kernel(u, bins: int) -> np.ndarray:
    """The trilinear kernel max(0, 1 - (B-1)|u|) in float32, the EST initialisation."""
    u = np.asarray(u, dtype=np.float32)
    slope = np.float32(bins - 1)
    return np.maximum(np.float32(0.0), np.float32(1.0) - slope * np.abs(u))


def bin_centres(bins: int) -> np.ndarray:
    """Bin centres t_n = n / (B-1), computed in float32 exactly as the torch module does."""
    return np.arange(bins, dtype=np.float32) / np.float32(bins - 1)


@dataclass(frozen=True, eq=False)
class KernelTable:
    """A kernel sampled on u in [-1, 1] at ``resolution`` intervals per bin spacing 1/(B-1).

    Node j sits at u_j = -1 + j / ((B-1) * resolution), so there are
    ``2 * (B-1) * resolution + 1`` nodes and every bin centre offset is a node.
    Between nodes the kernel is linearly interpolated. For a kernel that is
    piecewise linear with kinks on nodes only (the trilinear kernel, whose kinks
    are at 0 and +-1/(B-1)), interpolation reproduces it up to float rounding.
    For a learned ReLU MLP, which is piecewise linear with kinks anywhere, the
    error in a cell holding a kink with slope change ds is at most
    |ds| * h / 4 with h = 1 / ((B-1) * resolution).
    """

    values: np.ndarray
    bins: int
    resolution: int

    def __post_init__(self):
        if self.bins < 2:
            raise ConfigError(f"KernelTable.bins must be at least 2, got {self.bins}")
        if self.resolution < 1:
            raise ConfigError(f"KernelTable.resolution must be at least 1, got {self.resolution}")
        expected = 2 * (self.bins - 1) * self.resolution + 1
        values = np.ascontiguousarray(self.values, dtype=np.float32)
        if values.shape != (expected,):
            raise ConfigError(
                f"KernelTable.values must hold 2*(bins-1)*resolution+1 = {expected} nodes "
                f"for bins={self.bins}, resolution={self.resolution}; got shape {values.shape}"
            )
        if not np.all(np.isfinite(values)):
            raise ConfigError("KernelTable.values holds a non-finite value; re-tabulate the kernel")
        object.__setattr__(self, "values", values)

    @staticmethod
    def nodes(bins: int, resolution: int) -> np.ndarray:
        """The float64 offsets u_j at which a kernel is sampled."""
        steps = (bins - 1) * resolution
        return -1.0 + np.arange(2 * steps + 1, dtype=np.float64) / steps

    @classmethod
    def trilinear(cls, bins: int, resolution: int = 1) -> "KernelTable":
        """The trilinear kernel; exact with any resolution since its kinks fall on nodes."""
        return cls(trilinear_kernel(cls.nodes(bins, resolution), bins), bins, resolution)

    def __call__(self, u) -> np.ndarray:
        """Interpolate the table at offsets ``u`` (clamped to [-1, 1])."""
        return np.interp(np.asarray(u, dtype=np.float64), self.nodes(self.bins, self.resolution),
                         self.values.astype(np.float64)).astype(np.float32)
