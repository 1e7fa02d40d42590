"""Pure geometry: boxes, target-centred regions, cosine windows and scale pyramids.

Boxes are ``(x, y, w, h)`` floats in 0-based sensor pixels, (x, y) the top-left
corner. Pixel ``i`` covers ``[i, i+1)``, so a box's centre is ``x + w/2``.
Nothing here does I/O or touches torch.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from siamevent.errors import TrackingError

EXEMPLAR_SIZE = 127
INSTANCE_SIZE = 255


def check_box(box, name: str = "box") -> tuple[float, float, float, float]:
    """Return ``box`` as four floats; raise on NaN, infinity or non-positive size."""
    try:
        x, y, w, h = (float(v) for v in box)
    except (TypeError, ValueError) as exc:
        raise TrackingError(f"{name} must be four numbers x,y,w,h, got {box!r}") from exc
    if not all(math.isfinite(v) for v in (x, y, w, h)):
        raise TrackingError(f"{name} holds a non-finite value: {box!r}")
    if w <= 0 or h <= 0:
        raise TrackingError(f"{name} must have positive width and height, got w={w}, h={h}")
    return x, y, w, h


def box_center(box) -> tuple[float, float]:
    x, y, w, h = box
    return x + w / 2.0, y + h / 2.0


def xywh_to_cxcywh(box) -> tuple[float, float, float, float]:
    x, y, w, h = box
    return x + w / 2.0, y + h / 2.0, w, h


def cxcywh_to_xywh(box) -> tuple[float, float, float, float]:
    cx, cy, w, h = box
    return cx - w / 2.0, cy - h / 2.0, w, h


def context_padding(w: float, h: float) -> float:
    """The paper's (and SiamFC's) context margin p = (w + h) / 2."""
    return (w + h) / 2.0


def target_region_size(w: float, h: float, min_side: float = 0.0) -> tuple[float, float]:
    """The target-centred region (w + p) x (h + p), p = (w + h)/2.

    Equals the paper's (h/2 + 3w/2) x (w/2 + 3h/2). A region whose geometric-mean side is
    below ``min_side`` (pixels) is enlarged to it, keeping its aspect
    (``ModelConfig.min_region_frac``).
    """
    p = context_padding(w, h)
    rw, rh = w + p, h + p
    floor_factor = math.exp(region_floor_log(w, h, min_side))
    return rw * floor_factor, rh * floor_factor


def region_floor_log(w: float, h: float, min_side: float) -> float:
    """log of the factor by which ``min_side`` enlarges the target region of a ``w`` x ``h`` target (0 if none)."""
    p = context_padding(w, h)
    side = math.sqrt((w + p) * (h + p))
    return math.log(min_side / side) if side < min_side else 0.0


def search_region_size(w: float, h: float, exemplar: int = EXEMPLAR_SIZE,
                       instance: int = INSTANCE_SIZE, min_side: float = 0.0) -> tuple[float, float]:
    """The search region: the target region (floored at ``min_side`` as there) scaled by instance/exemplar (255/127)."""
    rw, rh = target_region_size(w, h, min_side)
    factor = instance / exemplar
    return rw * factor, rh * factor


def region_bounds(cx: float, cy: float, rw: float, rh: float) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)`` of a region of size ``rw x rh`` centred at ``(cx, cy)``."""
    return cx - rw / 2.0, cy - rh / 2.0, cx + rw / 2.0, cy + rh / 2.0


def clamp_box(box, width: int, height: int, min_size: float = 1.0) -> tuple[float, float, float, float]:
    """Clamp a box to the sensor: its size to [min_size, sensor] and its centre inside."""
    cx, cy, w, h = xywh_to_cxcywh(box)
    w = float(np.clip(w, min_size, width))
    h = float(np.clip(h, min_size, height))
    cx = float(np.clip(cx, 0.0, width))
    cy = float(np.clip(cy, 0.0, height))
    x = float(np.clip(cx - w / 2.0, 0.0, width - w))
    y = float(np.clip(cy - h / 2.0, 0.0, height - h))
    return x, y, w, h


def cosine_window(size: int) -> np.ndarray:
    """Normalised 2-D Hann window (sums to 1), SiamFC's displacement prior."""
    hann = np.hanning(size)
    window = np.outer(hann, hann)
    return window / window.sum()


def scale_factors(num_scales: int, scale_step: float) -> np.ndarray:
    """SiamFC's scale pyramid step ** [-(n-1)/2 .. (n-1)/2]."""
    exponents = np.arange(num_scales) - (num_scales - 1) / 2.0
    return scale_step ** exponents


def pixels_in_region(x: np.ndarray, y: np.ndarray, cx: float, cy: float, rw: float, rh: float) -> np.ndarray:
    """Per event: does the pixel centre ``(x + 0.5, y + 0.5)`` of integer sensor coordinates
    ``x``, ``y`` lie in the region of size ``rw x rh`` centred at ``(cx, cy)``?"""
    ix0, iy0, ix1, iy1 = pixel_bounds(cx, cy, rw, rh)
    if len(x) == 0 or ix1 <= ix0 or iy1 <= iy0:
        return np.zeros(len(x), dtype=bool)
    return (x >= ix0) & (x < ix1) & (y >= iy0) & (y < iy1)


def pixel_bounds(cx: float, cy: float, rw: float, rh: float) -> tuple[int, int, int, int]:
    """``(ix0, iy0, ix1, iy1)``: the integer pixels ``ix0 <= x < ix1``, ``iy0 <= y < iy1`` whose
    centres lie in the region (the test :func:`pixels_in_region` applies); empty when ``ix1 <= ix0``."""
    x0, y0, x1, y1 = region_bounds(cx, cy, rw, rh)
    # Integer bounds on the raw coordinates avoid a float copy of every event.
    return (max(int(np.ceil(x0 - 0.5)), 0), max(int(np.ceil(y0 - 0.5)), 0),
            int(np.ceil(x1 - 0.5)), int(np.ceil(y1 - 0.5)))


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


def latest_in_region(x: np.ndarray, y: np.ndarray, cx: float, cy: float, rw: float, rh: float,
                     wanted: int) -> tuple[int, int, int]:
    """The latest ``wanted`` of the time-ordered events whose pixel centres lie in the region
    (:func:`pixels_in_region`'s test), scanned from the end: ``(found, index, previous)``: how
    many there are (at most ``wanted``), the index of the earliest of them and of the one after
    it (-1 where there is none). Work stops once ``wanted`` are found, so a dense window costs
    only its latest events."""
    ix0, iy0, ix1, iy1 = pixel_bounds(cx, cy, rw, rh)
    if len(x) == 0 or ix1 <= ix0 or iy1 <= iy0 or wanted < 1:
        return 0, -1, -1
    return _latest_inside(x, y, ix0, iy0, ix1, iy1, int(wanted))


def density_limit(rw: float, rh: float, max_density: float) -> int:
    """How many events a ``rw x rh`` region may hold under a cap of ``max_density`` per pixel (at least 1)."""
    return max(int(max_density * rw * rh), 1)


def density_cut(x: np.ndarray, y: np.ndarray, cx: float, cy: float, rw: float, rh: float,
                max_density: float) -> int:
    """First index of the time-ordered events to keep so that the kept tail holds at most
    :func:`density_limit` of the events inside the region; 0 keeps them all."""
    limit = density_limit(rw, rh, max_density)
    found, _, start = latest_in_region(x, y, cx, cy, rw, rh, limit + 1)
    return start if found > limit else 0


def misses_sensor(box, width: int, height: int) -> bool:
    """Whether ``box`` lies wholly outside a ``width x height`` sensor (a sensor of unknown size: never)."""
    x, y, w, h = box
    return width > 0 and height > 0 and (x >= width or y >= height or x + w <= 0 or y + h <= 0)


def check_init_box(box, width: int, height: int) -> None:
    """An init box must overlap the sensor; the part outside it is clamped by the tracker."""
    x, y, w, h = check_box(box, "--init box")
    if misses_sensor((x, y, w, h), width, height):
        raise TrackingError(
            f"--init {x:g},{y:g},{w:g},{h:g} lies wholly outside the {width}x{height} sensor; "
            "give a box that overlaps it (x,y is the top-left corner, 0-based; a part outside is clamped; "
            "a file that states no sensor size, e.g. a text file without '# width=W height=H', "
            "gets its largest event x,y + 1)"
        )
