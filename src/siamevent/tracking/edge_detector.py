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

import numba as nb

from siamevent.events import EventStream
from siamevent.geometry import pixel_bounds, pixels_in_region, target_region_size


def region_mask(events: EventStream, cx: float, cy: float, rw: float, rh: float) -> np.ndarray:
    """Per event: does its pixel centre ``(x + 0.5, y + 0.5)`` lie in the region centred at (cx, cy)?"""
    return pixels_in_region(events.x, events.y, cx, cy, rw, rh)


def count_region_events(events: EventStream, cx: float, cy: float, rw: float, rh: float) -> int:
    """Events whose pixel centre ``(x + 0.5, y + 0.5)`` lies in the region centred at (cx, cy)."""
    return int(np.count_nonzero(region_mask(events, cx, cy, rw, rh)))


@nb.njit(cache=True, nogil=True)
def _latest_inside(x, y, ix0, iy0, ix1, iy1, wanted):
    """Scanning from the last event back until ``wanted`` inside events are met:
    ``(found, index, previous)``, the number met and the indices of the last two met (-1: none)."""
    found, index, previous = 0, -1, -1
    for i in range(len(x) - 1, -1, -1):
        if x[i] >= ix0 and x[i] < ix1 and y[i] >= iy0 and y[i] < iy1:
            found += 1
            previous, index = index, i
            if found == wanted:
                break
    return found, index, previous


def latest_region_events(events: EventStream, cx: float, cy: float, rw: float, rh: float,
                         wanted: int) -> tuple[int, int, int]:
    """The window's latest ``wanted`` events inside the region, scanned from its end:
    ``(found, index, previous)``: how many there are (at most ``wanted``), the index of the
    earliest of them and of the one after it (-1 where there is none).

    Work stops once ``wanted`` are found, so a dense window costs only its latest events: the
    edge detector needs one event beyond its threshold, the density cap its cap plus one.
    """
    ix0, iy0, ix1, iy1 = pixel_bounds(cx, cy, rw, rh)
    if len(events) == 0 or ix1 <= ix0 or iy1 <= iy0 or wanted < 1:
        return 0, -1, -1
    return _latest_inside(events.x, events.y, ix0, iy0, ix1, iy1, int(wanted))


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
        threshold = edge_threshold(w, h, self.ratio)
        found, _, _ = latest_region_events(events, center[0], center[1], rw, rh, int(np.floor(threshold)) + 1)
        return found <= threshold
