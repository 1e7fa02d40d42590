"""SiamEventNet: representation -> shared AlexNet-BN -> cross-correlation head.

With ``representation="frames"`` there is no event embedding and the backbone
takes 3-channel images: the SiamFC-on-frames baseline, trained by the same pipeline.
With ``template_input="frames"`` the template branch is a frames backbone of its own
and only the search branch embeds events.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from siamevent.models.backbone import AlexNetBN
from siamevent.models.config import ModelConfig
from siamevent.models.head import XCorrHead
from siamevent.models.scale_head import ScaleHead

FRAME_CHANNELS = 3
#: pixels whose absolute value is at most this count as empty in the "mean" normalisation
EMPTY_PIXEL = 1e-6


def normalize_crops(x: torch.Tensor, mode: str) -> torch.Tensor:
    """Rescale event crops ``(B, C, S, S)`` per ``ModelConfig.input_norm``."""
    if mode == "none":
        return x
    if mode == "log":
        return torch.sign(x) * torch.log1p(x.abs())
    magnitude = x.abs()
    occupied = (magnitude.sum(dim=1, keepdim=True) > EMPTY_PIXEL).to(x.dtype)
    pixels = occupied.sum(dim=(1, 2, 3), keepdim=True).clamp_min(1.0)
    mean = magnitude.sum(dim=(1, 2, 3), keepdim=True) / (pixels * x.shape[1])
    return x / mean.clamp_min(EMPTY_PIXEL)


class SiamEventNet(nn.Module):
    """``forward(z, x)``: template crops ``(B|1, C, 127, 127)`` and search crops ``(B, C, 255, 255)``
    give responses ``(B, 1, 17, 17)`` (sizes from ``config``)."""

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        self.config = config or ModelConfig()
        if self.config.representation == "frames":
            self.representation = None
            in_channels = FRAME_CHANNELS
        else:
            from siamevent.representations import make_representation

            self.representation = make_representation(self.config.representation, bins=self.config.bins,
                                                      decay_us=self.config.decay_us)
            in_channels = int(self.representation.num_channels)
        self.in_channels = in_channels
        self.backbone = AlexNetBN(in_channels, width_mult=self.config.width_mult)
        self.template_backbone = (AlexNetBN(FRAME_CHANNELS, width_mult=self.config.width_mult)
                                  if self.config.template_input == "frames" else None)
        self.head = XCorrHead(self.config.head_scale, learnable=self.config.head_learnable)
        self.scale_head = ScaleHead(self.backbone.out_channels) if self.config.scale_head else None

    @property
    def uses_events(self) -> bool:
        return self.representation is not None

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Backbone features of crops ``(B, C, S, S)``."""
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f"expected crops of shape (B, {self.in_channels}, S, S), got {tuple(x.shape)}"
            )
        return self.backbone(normalize_crops(x, self.config.input_norm))

    @property
    def template_channels(self) -> int:
        """Channels of the template crops: the frames' 3 with a frames template, else the search's."""
        return FRAME_CHANNELS if self.template_backbone is not None else self.in_channels

    def template_features(self, z: torch.Tensor) -> torch.Tensor:
        """Features of template crops: image crops through ``template_backbone`` with a frames
        template (``ModelConfig.template_input``), otherwise :meth:`features`."""
        if self.template_backbone is None:
            return self.features(z)
        if z.ndim != 4 or z.shape[1] != FRAME_CHANNELS:
            raise ValueError(f"expected template image crops of shape (B, 3, S, S), got {tuple(z.shape)}")
        return self.template_backbone(z)

    def correlate(self, zf: torch.Tensor, xf: torch.Tensor) -> torch.Tensor:
        """Response ``(B, 1, R, R)`` of template features against search features."""
        return self.head(zf, xf)

    def scale_maps(self, zf: torch.Tensor, xf: torch.Tensor) -> torch.Tensor:
        """Log size changes ``(B, 2, R, R)`` (width, height) at every response cell."""
        if self.scale_head is None:
            raise ValueError("this SiamEventNet has no scale head (ModelConfig.scale_head=False)")
        return self.scale_head(zf, xf)

    def forward(self, z: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.correlate(self.template_features(z), self.features(x))

    def embed(self, events: Sequence[torch.Tensor], height: int, width: int,
              windows: torch.Tensor | None = None) -> torch.Tensor:
        """Differentiable event embedding ``(N, C, height, width)`` (see ``siamevent.representations``)."""
        if self.representation is None:
            raise ValueError("this SiamEventNet takes frames (representation='frames'); it has no event embedding")
        return self.representation(list(events), height, width, windows)

    def embed_crops(self, regions, out_size: int, windows) -> torch.Tensor:
        """Differentiable crops ``(N, C, out_size, out_size)`` of ``siamevent.crops.RegionEvents``."""
        if self.representation is None:
            raise ValueError("this SiamEventNet takes frames (representation='frames'); it has no event embedding")
        from siamevent.crops import embed_regions_torch

        return embed_regions_torch(self.representation, regions, out_size, windows)
