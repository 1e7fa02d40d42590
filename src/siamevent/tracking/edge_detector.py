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
from siamevent.geometry import latest_in_region, pixels_in_region, target_region_size


def region_mask(events: EventStream, cx: float, cy: float, rw: float, rh: float) -> np.ndarray:
    """Per event: does its pixel centre ``(x + 0.5, y + 0.5)`` lie in the region centred at (cx, cy)?"""
    return pixels_in_region(events.x, events.y, cx, cy, rw, rh)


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
        return self.deciding_start(events.x, events.y, center, target_size) is None

    def deciding_start(self, x: np.ndarray, y: np.ndarray, center, target_size) -> int | None:
        """The index from which the time-ordered events already hold more than ``T`` in the region
        (so the update is not skipped, whatever came before), or None when they do not."""
        w, h = target_size
        rw, rh = target_region_size(w, h)
        threshold = edge_threshold(w, h, self.ratio)
        # scanned from the window's end, stopping one event past the threshold
        found, index, _ = latest_in_region(x, y, center[0], center[1], rw, rh, int(np.floor(threshold)) + 1)
        return index if found > threshold else None
