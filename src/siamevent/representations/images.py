"""Event count images (the one- and two-channel images of the paper's embedding ablation),
the two-channel time surface and the two-channel leaky integration."""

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


#: a time surface's decay over one window: the window's first instant is worth exp(-2)
SURFACE_DECAY = 2.0


class PolarityTimeSurface(EventRepresentation):
    """Two channels ``[OFF, ON]``: at each pixel, ``exp(-2 (1 - tau))`` of its latest event,
    ``tau`` the event's time normalised over the window (so 1 at the window's end, e^-2 at its
    start, 0 without an event): an exponentially decaying time surface (Lagorce et al., HOTS).

    Under camera motion an edge sweeps a band of pixels within one window; counts fill that
    band evenly, while the surface peaks where the edge is now and fades behind it, and it
    does not grow with the number of events.
    """

    num_channels = 2
    reduce = "max"

    def channel_values(self, batch):
        tau = batch.normalized_time()
        yield batch.on.to(torch.int64), torch.exp(-SURFACE_DECAY * (1.0 - tau))


#: default time constant of the leaky integration (``decay2``): an event 100 ms old counts e^-1
DECAY_TAU_US = 100_000.0


class PolarityDecayImage(EventRepresentation):
    """Two channels ``[OFF, ON]``: at each pixel, the sum over its events of
    ``exp(-(t1 - t) / tau_us)``, ``t1`` the window's end: a leaky integrator of each
    polarity (Scheerlinck et al., ACCV 2018, without frames), read at the window's end.

    ``ON - OFF`` is the log-brightness change a decaying memory has seen, roughly
    ``log I(t1)`` minus its recent average: under camera motion that is a high-passed image
    of the scene, with the target's appearance, where a short window's counts hold only
    thin bands at its edges. The decay is absolute (not over the window), so windows
    several time constants long (``TrackerConfig.window_mode="duration"``) read the same
    integrator whatever their length. ``signed_polarity`` tells ``--init-backbone`` to start
    conv1 from the frames network's filters with the sign of each polarity, so the frames
    network first sees ``ON - OFF`` as the image it knows.
    """

    num_channels = 2
    signed_polarity = True

    def __init__(self, tau_us: float = DECAY_TAU_US):
        super().__init__()
        self.tau_us = float(tau_us)

    def channel_values(self, batch):
        age = (batch.span - batch.dt).to(torch.float32)
        yield batch.on.to(torch.int64), torch.exp(-age / self.tau_us)
