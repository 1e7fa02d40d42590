"""Build a representation by name, directly or from a saved config."""

from __future__ import annotations

import dataclasses
from typing import Literal

from siamevent.config import StrictConfig
from siamevent.errors import ConfigError

REPRESENTATIONS = ("est", "count1", "count2", "voxel2", "surface2", "decay2")


def make_representation(name: str, bins: int = 9, *, hidden=(30, 30), decay_us: float | None = None):
    """``"est"`` (EST with ``bins`` bins per polarity and MLP ``hidden``), ``"count1"``,
    ``"count2"``, ``"voxel2"`` (the 2-bin voxel grid), ``"surface2"`` (the two-polarity
    time surface) or ``"decay2"`` (the two-polarity leaky integration, time constant ``decay_us``,
    default ``DECAY_TAU_US``); ``bins`` applies to EST only."""
    from siamevent.representations.est import EventSpikeTensor
    from siamevent.representations.images import (EventCountImage, PolarityCountImage, PolarityDecayImage,
                                                   PolarityTimeSurface)
    from siamevent.representations.voxel import VoxelGrid

    if name == "est":
        return EventSpikeTensor(bins=bins, hidden=hidden)
    if name == "count1":
        return EventCountImage()
    if name == "count2":
        return PolarityCountImage()
    if name == "voxel2":
        return VoxelGrid(bins=2)
    if name == "surface2":
        return PolarityTimeSurface()
    if name == "decay2":
        return PolarityDecayImage() if decay_us is None else PolarityDecayImage(decay_us)
    raise ConfigError(f"unknown representation {name!r}; choose one of {list(REPRESENTATIONS)}")


@dataclasses.dataclass(frozen=True)
class RepresentationConfig(StrictConfig):
    """The representation part of a model config; ``bins`` and ``hidden`` apply to EST."""

    name: Literal["est", "count1", "count2", "voxel2", "surface2", "decay2"] = "est"
    bins: int = 9
    hidden: tuple[int, ...] = (30, 30)

    def build(self):
        return make_representation(self.name, self.bins, hidden=self.hidden)

    @property
    def num_channels(self) -> int:
        return {"est": 2 * self.bins, "count1": 1, "count2": 2, "voxel2": 2, "surface2": 2, "decay2": 2}[self.name]

    def __post_init__(self):
        if self.name == "est" and self.bins < 2:
            raise ConfigError(f"RepresentationConfig.bins must be >= 2 for EST, got {self.bins}")
