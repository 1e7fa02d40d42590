"""Turn a batch of raw event tensors into the flat, filtered events every module scatters.

Input convention (docs/architecture.md): each sample is an ``(N_i, 4)`` tensor
with columns ``x, y, t, p`` in the coordinates of the H x W output grid, ``t``
raw microseconds and ``p`` 0/1 (``p > 0`` counts as ON, so +-1 works too).
An event goes to pixel ``(floor(x), floor(y))`` (pixel i covers [i, i+1), as in
:mod:`siamevent.geometry`); events outside the grid are ignored, and so are
events outside the sample's window ``[t0, t1]``. The default window is the min
and max t of all events passed for that sample. Time is normalised in float64
as ``(t - t0) / (t1 - t0)``; a zero-length window maps every event to 0.
Input tensors are never modified.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from siamevent.errors import EventValidationError


@dataclass(frozen=True)
class EventBatch:
    """The kept events of a batch, flattened: one entry per event, all 1-D tensors."""

    sample: torch.Tensor  # int64 index of the sample each event belongs to
    ix: torch.Tensor  # int64 column in [0, width)
    iy: torch.Tensor  # int64 row in [0, height)
    on: torch.Tensor  # bool, True for ON (p > 0)
    dt: torch.Tensor  # float64 t - t0 of the event's window
    span: torch.Tensor  # float64 t1 - t0 of the event's window
    num_samples: int
    height: int
    width: int

    def normalized_time(self) -> torch.Tensor:
        """(t - t0) / (t1 - t0) in float64, 0 where the window has zero length.

        Computed as ``(t - t0) * (1 / (t1 - t0))``, the fast path's expression, so both
        round identically (a multiply per event is cheaper there than a division).
        """
        positive = self.span > 0
        inverse = torch.where(positive, 1.0 / torch.where(positive, self.span, 1.0), 0.0)
        return self.dt * inverse


def check_grid(height, width) -> tuple[int, int]:
    try:
        h, w = int(height), int(width)
    except (TypeError, ValueError) as exc:
        raise EventValidationError(f"height and width must be integers, got {height!r}, {width!r}") from exc
    if h <= 0 or w <= 0 or h != height or w != width:
        raise EventValidationError(f"height and width must be positive integers, got {height!r}, {width!r}")
    return h, w


def gather_batch(events: Sequence[torch.Tensor], height: int, width: int,
                 windows: torch.Tensor | None = None) -> EventBatch:
    """Validate, concatenate and filter a batch of event sets of different lengths."""
    height, width = check_grid(height, width)
    if isinstance(events, torch.Tensor):
        raise EventValidationError(
            "events must be a list of (N_i, 4) tensors, one per sample; wrap a single sample as [events]"
        )
    events = list(events)
    for k, sample in enumerate(events):
        if not isinstance(sample, torch.Tensor) or sample.ndim != 2 or sample.shape[1] != 4:
            shape = tuple(sample.shape) if isinstance(sample, torch.Tensor) else type(sample).__name__
            raise EventValidationError(
                f"events[{k}] must be an (N, 4) tensor with columns x, y, t, p; got {shape}"
            )
    device = events[0].device if events else torch.device("cpu")
    num_samples = len(events)
    lengths = torch.tensor([len(s) for s in events], dtype=torch.int64, device=device)
    flat = (torch.cat([s.to(torch.float64) for s in events]) if events
            else torch.zeros((0, 4), dtype=torch.float64, device=device))
    sample = torch.repeat_interleave(torch.arange(num_samples, device=device), lengths)
    t = flat[:, 2]

    if windows is None:
        starts = [s[:, 2].to(torch.float64).min() if len(s) else flat.new_zeros(()) for s in events]
        ends = [s[:, 2].to(torch.float64).max() if len(s) else flat.new_zeros(()) for s in events]
        t0 = torch.stack(starts) if events else flat.new_zeros(0)
        t1 = torch.stack(ends) if events else flat.new_zeros(0)
    else:
        windows = torch.as_tensor(windows, device=device).to(torch.float64)
        if windows.shape != (num_samples, 2):
            raise EventValidationError(
                f"windows must have shape ({num_samples}, 2) holding (t0, t1) per sample; "
                f"got {tuple(windows.shape)}"
            )
        if bool(torch.any(windows[:, 1] < windows[:, 0])):
            bad = int(torch.nonzero(windows[:, 1] < windows[:, 0])[0])
            raise EventValidationError(
                f"windows[{bad}] ends before it starts: t0={windows[bad, 0].item()}, "
                f"t1={windows[bad, 1].item()}; pass t1 >= t0"
            )
        t0, t1 = windows[:, 0], windows[:, 1]

    ix = torch.floor(flat[:, 0]).to(torch.int64)
    iy = torch.floor(flat[:, 1]).to(torch.int64)
    t0_event, t1_event = t0[sample], t1[sample]
    keep = (ix >= 0) & (ix < width) & (iy >= 0) & (iy < height) & (t >= t0_event) & (t <= t1_event)
    return EventBatch(
        sample=sample[keep],
        ix=ix[keep],
        iy=iy[keep],
        on=flat[keep, 3] > 0,
        dt=(t - t0_event)[keep],
        span=(t1_event - t0_event)[keep],
        num_samples=num_samples,
        height=height,
        width=width,
    )
