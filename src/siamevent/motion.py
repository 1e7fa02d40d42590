"""Global motion compensation of a region's events by contrast maximisation (Gallego et al., CVPR 2018).

Under camera motion an edge sweeps a band of pixels within one window, and a count image
of the window holds those bands rather than the edges. Warping every event along one
constant image velocity to the window's end, ``x' = x - v (t - t_end)``, with the ``v``
that makes the warped count image sharpest (largest sum of squared counts, the variance
up to a constant), puts the events of whatever moves with that velocity back on their
edges at ``t_end``: under camera motion the whole scene, whose image then looks like the
edge-initialised template (sharp edges of every orientation).

``v`` is searched coarse to fine over displacements of at most ``MAX_SHIFT_PX`` across the
window: 4 px steps, then 1 px, then 1/4 px around the best, about 180 images of the
region's events with bilinear votes (a smooth objective), in numba. Warped coordinates are
rounded to the grid, so the result is a :class:`~siamevent.crops.RegionEvents` like any
other; events warped off the grid are dropped.
"""

from __future__ import annotations

import dataclasses

import numba as nb
import numpy as np

from siamevent.crops import RegionEvents

#: the largest displacement (pixels) across one window that the search considers
MAX_SHIFT_PX = 16.0
#: the coarse-to-fine steps (pixels) and the half-width (in steps) searched at each
SEARCH_STEPS = ((4.0, 4), (1.0, 3), (0.25, 3))


@nb.njit(cache=True, nogil=True)
def _sharpness(x, y, age, dx, dy, image):
    """Sum of squared bilinear counts of the events moved by ``(dx, dy) * age``."""
    height, width = image.shape
    image[:, :] = 0.0
    for i in range(len(x)):
        fx = x[i] + dx * age[i]
        fy = y[i] + dy * age[i]
        if fx < 0.0 or fy < 0.0 or fx >= width - 1 or fy >= height - 1:
            continue
        ix, iy = int(fx), int(fy)
        ax, ay = fx - ix, fy - iy
        image[iy, ix] += (1.0 - ax) * (1.0 - ay)
        image[iy, ix + 1] += ax * (1.0 - ay)
        image[iy + 1, ix] += (1.0 - ax) * ay
        image[iy + 1, ix + 1] += ax * ay
    total = 0.0
    for r in range(height):
        for c in range(width):
            total += image[r, c] * image[r, c]
    return total


@nb.njit(cache=True, nogil=True)
def _best_shift(x, y, age, width, height, steps, half_widths, max_shift):
    image = np.zeros((height, width), dtype=np.float64)
    best_dx, best_dy = 0.0, 0.0
    best = _sharpness(x, y, age, 0.0, 0.0, image)
    for level in range(len(steps)):
        step, half = steps[level], half_widths[level]
        centre_dx, centre_dy = best_dx, best_dy
        for i in range(-half, half + 1):
            for j in range(-half, half + 1):
                dx, dy = centre_dx + i * step, centre_dy + j * step
                if abs(dx) > max_shift or abs(dy) > max_shift or (i == 0 and j == 0):
                    continue
                value = _sharpness(x, y, age, dx, dy, image)
                if value > best:
                    best, best_dx, best_dy = value, dx, dy
    return best_dx, best_dy


def _ages(region: RegionEvents, t_end: int) -> np.ndarray | None:
    """Each event's ``(t_end - t) / span``, ``span`` from the region's first event to ``t_end``;
    None when there is nothing to warp (fewer than two events, a degenerate grid, no span)."""
    if len(region) < 2 or region.grid_width < 2 or region.grid_height < 2:
        return None
    t = region.t.astype(np.int64)
    span = float(int(t_end) - int(t.min()))
    if span <= 0:
        return None
    return (int(t_end) - t).astype(np.float64) / span


def _shift(region: RegionEvents, age: np.ndarray) -> tuple[float, float]:
    steps = np.array([s for s, _ in SEARCH_STEPS], dtype=np.float64)
    halves = np.array([h for _, h in SEARCH_STEPS], dtype=np.int64)
    return _best_shift(region.x.astype(np.float64), region.y.astype(np.float64), age,
                       int(region.grid_width), int(region.grid_height), steps, halves, MAX_SHIFT_PX)


def window_shift(region: RegionEvents, t_end: int) -> tuple[float, float]:
    """The displacement ``(dx, dy)`` (pixels, over the window) that sharpens ``region``'s events most.

    An event at time ``t`` moves by ``(dx, dy) * (t_end - t) / span``, ``span`` the time
    from the region's first event to ``t_end``; no events or a zero span give ``(0, 0)``.
    """
    age = _ages(region, t_end)
    return (0.0, 0.0) if age is None else _shift(region, age)


def compensate_motion(region: RegionEvents, t_end: int) -> RegionEvents:
    """``region``'s events warped to ``t_end`` along the sharpest global motion (:func:`window_shift`)."""
    age = _ages(region, t_end)
    if age is None:
        return region
    dx, dy = _shift(region, age)
    if dx == 0.0 and dy == 0.0:
        return region
    x = np.rint(region.x + dx * age).astype(np.int64)
    y = np.rint(region.y + dy * age).astype(np.int64)
    keep = (x >= 0) & (x < region.grid_width) & (y >= 0) & (y < region.grid_height)
    return dataclasses.replace(region, x=x[keep], y=y[keep], t=region.t[keep], p=region.p[keep])
