"""Cross-correlation head: the template features slide over the search features.

Choice: a **learnable** scalar scale and bias (``learnable=True``, the default).
With BN after conv5 both branches' features are normalised, so the raw
correlation of a 6x6x256 template grows with the feature count, not with the
data; a fixed 0.001 (siamfc-pytorch) only fits one width and crop size. A learned
scale + bias is SiamFC's original MatConvNet "adjust" layer and lets the logits
find their range for any ``width_mult`` or crop size; it starts at
``out_scale`` and 0, so at initialisation it equals the fixed head.
``learnable=False`` keeps siamfc-pytorch's fixed scale and no bias.

The scale is learned as ``out_scale * exp(log_gain)``: the raw correlations are
in the thousands, so a plain scale parameter gets gradients ~1000x those of the
backbone and one SGD step at lr 1e-2 blows the logits up; the gradient of
``log_gain`` is of the order of the logits themselves.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def cross_correlate(zf: torch.Tensor, xf: torch.Tensor) -> torch.Tensor:
    """Per-sample valid correlation ``(B|1, C, h, w) * (B, C, H, W) -> (B, 1, H-h+1, W-w+1)``.

    A template batch of 1 is shared by every search crop (the tracker's scale pyramid).
    """
    if zf.shape[1] != xf.shape[1]:
        raise ValueError(f"template has {zf.shape[1]} channels but search has {xf.shape[1]}")
    batch = xf.shape[0]
    if zf.shape[0] == 1 and batch > 1:
        return F.conv2d(xf, zf)
    if zf.shape[0] != batch:
        raise ValueError(f"template batch {zf.shape[0]} does not match search batch {batch}")
    # One grouped convolution correlates every pair at once (siamfc-pytorch's trick).
    out = F.conv2d(xf.reshape(1, -1, xf.shape[2], xf.shape[3]), zf, groups=batch)
    return out.reshape(batch, 1, out.shape[2], out.shape[3])


class XCorrHead(nn.Module):
    """``response = scale * (zf ⋆ xf) + bias`` with scale/bias learnable or fixed."""

    def __init__(self, out_scale: float = 0.001, learnable: bool = True):
        super().__init__()
        self.learnable = learnable
        self.register_buffer("out_scale", torch.tensor(float(out_scale)))
        if learnable:
            self.log_gain = nn.Parameter(torch.zeros(()))
            self.bias = nn.Parameter(torch.zeros(()))
        else:
            self.register_buffer("log_gain", torch.zeros(()))
            self.register_buffer("bias", torch.zeros(()))

    @property
    def scale(self) -> torch.Tensor:
        return self.out_scale * torch.exp(self.log_gain)

    def forward(self, zf: torch.Tensor, xf: torch.Tensor) -> torch.Tensor:
        return cross_correlate(zf, xf) * self.scale + self.bias
