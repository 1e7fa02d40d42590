"""The polarity-signed voxel grid with bilinear interpolation in time (Zhu et al. 2019).

This is the "two-channel voxel" of the paper's ablation with ``bins=2``. It
follows tonic's ``ToVoxelGrid`` (``tonic.functional.to_voxel_grid_numpy``)
exactly, so the two can be compared on the same events:

* time is scaled to ``ts = B * (t - t0) / (t1 - t0)`` in float64 (tonic takes
  t0, t1 from the first and last event; here they are the sample's window,
  by default its min and max t, which agree for time-sorted events);
* bin ``n`` sits at ``ts = n``: an event adds ``pol * (1 - frac)`` to bin
  ``floor(ts)`` and ``pol * frac`` to bin ``floor(ts) + 1`` when that bin exists;
* so an event with ``ts >= B``, i.e. at t1 itself, falls in no bin and is
  dropped, as in tonic (the last event of every tonic sample is lost);
* ``pol`` is +1 for ON and -1 for OFF. Tonic gets the sign only when ``p`` is
  an integer field: with its own ``events_struct`` (``p`` bool) the line
  ``pols[pols == 0] = -1`` stores True, so tonic's grid is then unsigned.
* A zero-length window puts every event at ``ts = 0`` (tonic divides by zero).
"""

from __future__ import annotations

import torch

from siamevent.errors import ConfigError
from siamevent.representations.base import EventRepresentation


class VoxelGrid(EventRepresentation):
    """``bins`` channels, one per time bin, each the signed bilinear sum of its events."""

    def __init__(self, bins: int = 2):
        super().__init__()
        if int(bins) != bins or bins < 1:
            raise ConfigError(f"VoxelGrid.bins must be a positive integer, got {bins!r}")
        self.bins = int(bins)
        self.num_channels = self.bins

    def channel_values(self, batch):
        positive = batch.span > 0
        scaled = torch.where(positive, self.bins * batch.dt / torch.where(positive, batch.span, 1.0), 0.0)
        inside = scaled < self.bins
        floor = torch.floor(scaled)
        frac = scaled - floor
        lower = torch.clamp(floor.to(torch.int64), max=self.bins - 1)
        sign = torch.where(batch.on, 1.0, -1.0).to(torch.float64)
        # dropped events keep a valid channel and add zero, so no per-channel re-indexing is needed
        weight_lower = torch.where(inside, sign * (1.0 - frac), 0.0)
        weight_upper = torch.where(inside & (lower + 1 < self.bins), sign * frac, 0.0)
        yield lower, weight_lower
        yield torch.clamp(lower + 1, max=self.bins - 1), weight_upper
