"""The SiamEvent edge detector: pause the tracker when the target region is static.

An event camera is silent where nothing moves, so in a static scene the update
window holds few events near the target and the embedded search tensor is
mostly empty; matching it drifts. The paper (Sec. III-C, Eq. 3) counts the
events ``N_e`` of the window inside the target-centred region
(h/2 + 3w/2) x (w/2 + 3h/2) and pauses when ``N_e <= T``, with
``T = 0.05 x`` that region's area. A paused update keeps the previous box and
runs neither the embedding nor the network, which is also why it makes
tracking cheaper wherever the scene is static (docs/tracking.md).
"""

from __future__ import annotations

import numpy as np

from siamevent.events import EventStream
from siamevent.geometry import region_bounds, target_region_size


def region_mask(events: EventStream, cx: float, cy: float, rw: float, rh: float) -> np.ndarray:
    """Per event: does its pixel centre ``(x + 0.5, y + 0.5)`` lie in the region centred at (cx, cy)?"""
    x0, y0, x1, y1 = region_bounds(cx, cy, rw, rh)
    # Integer bounds on the raw uint16 coordinates avoid a float copy of every event.
    ix0, iy0 = int(np.ceil(x0 - 0.5)), int(np.ceil(y0 - 0.5))
    ix1, iy1 = int(np.ceil(x1 - 0.5)), int(np.ceil(y1 - 0.5))
    if len(events) == 0 or ix1 <= max(ix0, 0) or iy1 <= max(iy0, 0):
        return np.zeros(len(events), dtype=bool)
    x, y = events.x, events.y
    return (x >= max(ix0, 0)) & (x < ix1) & (y >= max(iy0, 0)) & (y < iy1)


def count_region_events(events: EventStream, cx: float, cy: float, rw: float, rh: float) -> int:
    """Events whose pixel centre ``(x + 0.5, y + 0.5)`` lies in the region centred at (cx, cy)."""
    return int(np.count_nonzero(region_mask(events, cx, cy, rw, rh)))


def edge_threshold(w: float, h: float, ratio: float) -> float:
    """``T = ratio x`` area of the target-centred region of a ``w x h`` target."""
    rw, rh = target_region_size(w, h)
    return ratio * rw * rh


class EdgeDetector:
    """Decide per update whether the target region holds enough events to track."""

    def __init__(self, ratio: float = 0.05):
        self.ratio = float(ratio)

    def is_static(self, events: EventStream, center, target_size) -> bool:
        """True when the update must be skipped (``N_e <= T``)."""
        w, h = target_size
        rw, rh = target_region_size(w, h)
        count = count_region_events(events, center[0], center[1], rw, rh)
        return count <= edge_threshold(w, h, self.ratio)
