"""The base of every representation module: gather a batch, scatter per-channel values."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence

import torch
from torch import nn

from siamevent.representations.batch import EventBatch, gather_batch


class EventRepresentation(nn.Module, ABC):
    """Maps a batch of event sets to a ``(N, num_channels, H, W)`` float32 tensor.

    Subclasses set ``num_channels`` and implement :meth:`channel_values`, which
    yields ``(channel, value)`` pairs of per-event tensors; this class adds each
    value into its channel at the event's pixel (or keeps the largest, with ``reduce = "max"``).
    """

    num_channels: int
    #: how values meeting at one pixel combine: "sum" (counts, kernels) or "max" (time surfaces)
    reduce: str = "sum"

    @abstractmethod
    def channel_values(self, batch: EventBatch) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        """Yield ``(channel, value)`` per-event tensor pairs to add into the output."""

    def forward(self, events: Sequence[torch.Tensor], height: int, width: int,
                windows: torch.Tensor | None = None) -> torch.Tensor:
        """``events``: one ``(N_i, 4)`` tensor (x, y, t, p) per sample; ``windows``: ``(N, 2)`` (t0, t1) or None."""
        batch = gather_batch(events, height, width, windows)
        device = batch.ix.device
        plane = batch.iy * batch.width + batch.ix
        sample_offset = batch.sample * self.num_channels
        size = batch.num_samples * self.num_channels * batch.height * batch.width
        out = torch.zeros(size, dtype=torch.float32, device=device)
        for channel, value in self.channel_values(batch):
            index = (sample_offset + channel) * (batch.height * batch.width) + plane
            if self.reduce == "max":  # every value is positive, so the zeros of empty pixels never win
                out = out.scatter_reduce(0, index, value.to(torch.float32), "amax", include_self=True)
            else:
                out = out.index_add(0, index, value.to(torch.float32))
        return out.view(batch.num_samples, self.num_channels, batch.height, batch.width)
