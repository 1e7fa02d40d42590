"""Event count images: the one- and two-channel images of the paper's embedding ablation."""

from __future__ import annotations

import torch

from siamevent.representations.base import EventRepresentation


class EventCountImage(EventRepresentation):
    """One channel: the number of events at each pixel, both polarities together."""

    num_channels = 1

    def channel_values(self, batch):
        yield torch.zeros_like(batch.ix), torch.ones_like(batch.dt, dtype=torch.float32)


class PolarityCountImage(EventRepresentation):
    """Two channels ``[OFF, ON]``: the number of events of each polarity at each pixel."""

    num_channels = 2

    def channel_values(self, batch):
        yield batch.on.to(torch.int64), torch.ones_like(batch.dt, dtype=torch.float32)
