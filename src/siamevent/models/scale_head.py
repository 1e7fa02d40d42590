"""Scale head: the target's size change, read at every response cell.

The ``fast`` preset searches one scale: its network cannot tell scales apart by
its response peaks (three scales did not help on `val`), so the box keeps its first
size. This head regresses the size instead, as SiamRPN's and SiamFC++'s box
branches do, from what the response head throws away: the **depthwise**
correlation of template and search features (one map per channel, not their sum)
beside the search features under each cell. At cell ``(i, j)`` it gives
``(log(w / w_search), log(h / h_search))``, the log ratio of the target's true size
to the size the search region was cut for, so the tracker multiplies its size by
``exp`` of the value at its peak.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

#: the log size changes the head can express; the pairs it learns from stay inside them
MAX_LOG_CHANGE = 0.7


def depthwise_correlate(zf: torch.Tensor, xf: torch.Tensor) -> torch.Tensor:
    """Per-channel valid correlation ``(B|1, C, h, w) * (B, C, H, W) -> (B, C, H-h+1, W-w+1)``."""
    if zf.shape[1] != xf.shape[1]:
        raise ValueError(f"template has {zf.shape[1]} channels but search has {xf.shape[1]}")
    batch, channels = xf.shape[:2]
    if zf.shape[0] == 1:
        # One template for every search crop (the tracker's scales): its groups do not depend
        # on the batch, so an ONNX export of it serves any number of scales.
        return F.conv2d(xf, zf.reshape(channels, 1, zf.shape[2], zf.shape[3]), groups=channels)
    if zf.shape[0] != batch:
        raise ValueError(f"template batch {zf.shape[0]} does not match search batch {batch}")
    out = F.conv2d(xf.reshape(1, batch * channels, xf.shape[2], xf.shape[3]),
                   zf.reshape(batch * channels, 1, zf.shape[2], zf.shape[3]), groups=batch * channels)
    return out.reshape(batch, channels, out.shape[2], out.shape[3])


class ScaleHead(nn.Module):
    """``(zf, xf) -> (B, 2, R, R)``: log width and height change at each response cell."""

    def __init__(self, channels: int, hidden: int = 64):
        super().__init__()
        self.correlation_norm = nn.BatchNorm2d(channels)
        self.search_norm = nn.BatchNorm2d(channels)
        self.body = nn.Sequential(
            nn.Conv2d(2 * channels, hidden, 3, padding=1), nn.BatchNorm2d(hidden), nn.ReLU(inplace=True),
            nn.Conv2d(hidden, hidden, 3, padding=1), nn.BatchNorm2d(hidden), nn.ReLU(inplace=True),
            nn.Conv2d(hidden, 2, 1),
        )
        nn.init.zeros_(self.body[-1].weight)  # starts at "no change"
        nn.init.zeros_(self.body[-1].bias)

    def forward(self, zf: torch.Tensor, xf: torch.Tensor) -> torch.Tensor:
        correlation = depthwise_correlate(zf, xf)
        # the search features under each cell's template footprint, averaged
        search = F.avg_pool2d(xf, kernel_size=(zf.shape[2], zf.shape[3]), stride=1)
        features = torch.cat([self.correlation_norm(correlation), self.search_norm(search)], dim=1)
        return MAX_LOG_CHANGE * torch.tanh(self.body(features))
