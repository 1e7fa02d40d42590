"""The Event Spike Tensor (Gehrig et al., ICCV 2019) as SiamEvent uses it.

For each polarity and each of B bins centred at t_n = n / (B-1),

    S[p, n, y, x] = sum over events e at (x, y) with polarity p of  f(e) * k(t_e - t_n)

with ``t_e`` the event's normalised time in [0, 1]. As in Gehrig's reference
code (``QuantizationLayer`` in rpg_event_representation_learning), the
measurement field is the normalised timestamp itself, f(e) = t_e, so recent
events weigh more and the oldest event of a window weighs 0. The spatial
kernel is the nearest pixel. The temporal kernel k is a learnable MLP
1 -> hidden -> 1 with ReLU activations, initialised exactly to the trilinear
kernel max(0, 1 - (B-1)|u|), the paper's choice. Gehrig fits that kernel by
regression with LeakyReLU; here it is constructed:

    k(u) = ReLU(1 - a * ReLU(u) - a * ReLU(-u)),   a = B - 1

uses two first-layer units and one second-layer unit; further layers pass
that unit through (ReLU is the identity on k >= 0). Every other unit keeps
PyTorch's random incoming weights but gets zero outgoing weights, so the
output is exactly trilinear while those units still receive gradients
(all-zero units would be dead: ReLU'(0) = 0 and zero outgoing weights).

Differences from Gehrig's code: time is normalised as (t - t0)/(t1 - t0)
over the sample's window rather than t / max(t), and the polarity order is
fixed as documented below.
"""

from __future__ import annotations

import torch
from torch import nn

from siamevent.errors import ConfigError
from siamevent.representations.base import EventRepresentation
from siamevent.representations.kernels import KernelTable


def _check_hidden(hidden) -> tuple[int, ...]:
    try:
        sizes = tuple(int(h) for h in hidden)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"EventSpikeTensor.hidden must be a list of layer widths, got {hidden!r}") from exc
    if len(sizes) < 2 or sizes[0] < 2 or min(sizes) < 1:
        raise ConfigError(
            f"EventSpikeTensor.hidden must hold at least two layer widths, the first >= 2 "
            f"(the exact trilinear initialisation needs them), got {hidden!r}; the paper's is (30, 30)"
        )
    return sizes


class EventSpikeTensor(EventRepresentation):
    """EST with ``2 * bins`` channels ordered ``[OFF bin 0..B-1, ON bin 0..B-1]``.

    ``forward(events, height, width, windows=None) -> (N, 2B, H, W)`` float32,
    differentiable with respect to the value-layer (MLP) parameters.
    """

    def __init__(self, bins: int = 9, hidden=(30, 30)):
        super().__init__()
        if int(bins) != bins or bins < 2:
            raise ConfigError(f"EventSpikeTensor.bins must be an integer >= 2, got {bins!r}")
        self.bins = int(bins)
        self.hidden = _check_hidden(hidden)
        self.num_channels = 2 * self.bins
        widths = (1, *self.hidden, 1)
        layers: list[nn.Module] = []
        for k, (fan_in, fan_out) in enumerate(zip(widths[:-1], widths[1:])):
            layers.append(nn.Linear(fan_in, fan_out))
            if k < len(widths) - 2:
                layers.append(nn.ReLU())
        self.value_layer = nn.Sequential(*layers)
        self.register_buffer(
            "bin_centres", torch.arange(self.bins, dtype=torch.float32) / float(self.bins - 1),
            persistent=False,
        )
        self.reset_to_trilinear()

    @property
    def linear_layers(self) -> list[nn.Linear]:
        return [m for m in self.value_layer if isinstance(m, nn.Linear)]

    @torch.no_grad()
    def reset_to_trilinear(self) -> None:
        """Set the value layer to exactly max(0, 1 - (B-1)|u|), keeping spare units trainable."""
        slope = float(self.bins - 1)
        first, second, *rest = self.linear_layers
        first.weight[:2] = torch.tensor([[1.0], [-1.0]])
        first.bias[:2] = 0.0
        second.weight[0] = 0.0
        second.weight[0, :2] = -slope
        second.bias[0] = 1.0
        for layer in rest:
            layer.weight[0] = 0.0
            layer.weight[0, 0] = 1.0
            layer.bias[0] = 0.0

    def kernel(self, offsets: torch.Tensor) -> torch.Tensor:
        """k(u) for a tensor of time offsets u (any shape), float32."""
        flat = offsets.to(torch.float32).reshape(-1, 1)
        return self.value_layer(flat).reshape(offsets.shape)

    def kernel_table(self, resolution: int = 256) -> KernelTable:
        """Tabulate the current kernel on [-1, 1] for the fast path (see :class:`KernelTable`)."""
        nodes = KernelTable.nodes(self.bins, int(resolution))
        device = self.bin_centres.device
        with torch.no_grad():
            values = self.kernel(torch.as_tensor(nodes, dtype=torch.float32, device=device))
        return KernelTable(values.cpu().numpy(), self.bins, int(resolution))

    def channel_values(self, batch):
        time = batch.normalized_time().to(torch.float32)
        polarity_offset = batch.on.to(torch.int64) * self.bins
        for n in range(self.bins):
            yield polarity_offset + n, time * self.kernel(time - self.bin_centres[n])
