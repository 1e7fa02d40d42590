"""SiamFC's AlexNet with BatchNorm after every convolution, conv5 included.

The paper (Sec. 3.3) adds BN "after every convolutional layer"; siamfc-pytorch's
``AlexNetV1`` leaves conv5 bare, so this is the one structural difference. The
conv5 BN has no ReLU after it: the features are correlated as they are, and a
ReLU would zero half of them. No padding anywhere, so the network stays fully
convolutional with total stride 8 and a 127 crop gives a 6x6 feature map.
"""

from __future__ import annotations

import torch
from torch import nn

#: SiamFC's channel counts for conv1..conv5
ALEXNET_CHANNELS = (96, 256, 384, 384, 256)


def _batch_norm(channels: int) -> nn.BatchNorm2d:
    # siamfc-pytorch's settings: a small eps (sparse event inputs give tiny variances)
    # and a slow running-average momentum.
    return nn.BatchNorm2d(channels, eps=1e-6, momentum=0.05)


def _scaled(channels: int, width_mult: float) -> int:
    # Even counts keep the two-group convolutions valid.
    return max(2, 2 * round(channels * width_mult / 2))


class AlexNetBN(nn.Module):
    """Feature extractor: ``(B, in_channels, S, S) -> (B, C5, (S - 87) / 8 + 1, ...)``."""

    def __init__(self, in_channels: int, width_mult: float = 1.0):
        super().__init__()
        c1, c2, c3, c4, c5 = (_scaled(c, width_mult) for c in ALEXNET_CHANNELS)
        self.in_channels = in_channels
        self.out_channels = c5
        self.conv1 = nn.Sequential(
            nn.Conv2d(in_channels, c1, 11, 2), _batch_norm(c1), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2)
        )
        self.conv2 = nn.Sequential(
            nn.Conv2d(c1, c2, 5, 1, groups=2), _batch_norm(c2), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2)
        )
        self.conv3 = nn.Sequential(nn.Conv2d(c2, c3, 3, 1), _batch_norm(c3), nn.ReLU(inplace=True))
        self.conv4 = nn.Sequential(nn.Conv2d(c3, c4, 3, 1, groups=2), _batch_norm(c4), nn.ReLU(inplace=True))
        self.conv5 = nn.Sequential(nn.Conv2d(c4, c5, 3, 1, groups=2), _batch_norm(c5))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """siamfc-pytorch's initialisation: Kaiming-normal convolutions, unit BN."""
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
                nn.init.zeros_(module.bias)
            elif isinstance(module, nn.BatchNorm2d):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv1(x)
        x = self.conv2(x)
        x = self.conv3(x)
        x = self.conv4(x)
        return self.conv5(x)
