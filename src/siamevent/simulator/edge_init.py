"""Target edge initialisation (SiamEvent, Sec. 3.3).

The paper moves the simulator's virtual camera over the first frame,
horizontally then vertically, by 0.01 x (target width + height) pixels, so that
the target's edges of every orientation fire, not only those across the motion.

``min_shift_px`` puts a floor under that sweep. The paper's targets span a hundred
pixels or more, so 0.01 x (w + h) moves the camera by a pixel or two; the targets of
videos 320 px wide span 5 to 60 pixels, and their sweep of 0.05 to 0.9 px fires only
the sharpest edges, while one tracker update sees several pixels of real motion.
"""

from __future__ import annotations

import cv2
import numpy as np

from siamevent.errors import SimulationError
from siamevent.events.container import EventStream
from siamevent.geometry import check_box
from siamevent.simulator.config import SimulatorConfig
from siamevent.simulator.esim import EventSimulator, to_grayscale


def camera_path(shift_px: float, steps: int, direction: tuple[float, float] | None = None) -> list[tuple[float, float]]:
    """Image offsets (dx, dy): from rest, ``steps`` moves right to ``shift_px``, then ``steps`` down;
    with ``direction``, ``2 steps`` moves along that vector instead, as far (``2 shift_px``)."""
    offsets = [(0.0, 0.0)]
    if direction is not None:
        ux, uy = direction
        norm = float(np.hypot(ux, uy))
        if not np.isfinite(norm) or norm == 0.0:
            raise SimulationError(f"camera_path: direction must be a finite non-zero vector, got {direction}")
        ux, uy = ux / norm, uy / norm
        return offsets + [(shift_px * k / steps * ux, shift_px * k / steps * uy) for k in range(1, 2 * steps + 1)]
    offsets += [(shift_px * k / steps, 0.0) for k in range(1, steps + 1)]
    offsets += [(shift_px, shift_px * k / steps) for k in range(1, steps + 1)]
    return offsets


def sweep_length(box_w: float, box_h: float, shift_fraction: float = 0.01, min_shift_px: float = 0.0) -> float:
    """How far (pixels, per axis) the virtual camera moves for a ``box_w`` x ``box_h`` target."""
    return max(shift_fraction * (float(box_w) + float(box_h)), float(min_shift_px))


def target_edge_events(
    frame: np.ndarray,
    box,
    t_us: int = 0,
    config: SimulatorConfig = SimulatorConfig(),
    shift_fraction: float = 0.01,
    steps: int = 8,
    duration_us: int = 10_000,
    min_shift_px: float = 0.0,
    direction: tuple[float, float] | None = None,
) -> EventStream:
    """Events of a virtual camera sweep over ``frame``, timestamped in ``(t_us - duration_us, t_us]``.

    ``box`` is the target ``x, y, w, h``; only its size matters (it sets the sweep
    length: ``max(shift_fraction * (w + h), min_shift_px)``). Events are in full sensor
    coordinates; the tracker crops them. ``direction`` (image x, y) sweeps in a straight line the
    way the image content moves, so that the edges fire with the polarities of a target moving
    that way (:func:`camera_path`).
    """
    _, _, box_w, box_h = check_box(box, "target_edge_events: box")
    if steps < 1:
        raise SimulationError(f"target_edge_events: steps must be >= 1, got {steps}")
    if not shift_fraction > 0:
        raise SimulationError(f"target_edge_events: shift_fraction must be > 0, got {shift_fraction}")
    if not min_shift_px >= 0:
        raise SimulationError(f"target_edge_events: min_shift_px must be >= 0, got {min_shift_px}")
    num_moves = 2 * steps
    if duration_us < num_moves:
        raise SimulationError(
            f"target_edge_events: duration_us={duration_us} is shorter than the {num_moves} "
            "camera moves (1 us each at least); raise duration_us or lower steps"
        )
    image = to_grayscale(frame).astype(np.float32)
    height, width = image.shape
    simulator = EventSimulator(width, height, config)
    t_start = int(t_us) - int(duration_us)
    chunks = []
    for k, (dx, dy) in enumerate(camera_path(sweep_length(box_w, box_h, shift_fraction, min_shift_px), steps, direction)):
        warp = np.float32([[1, 0, dx], [0, 1, dy]])
        moved = cv2.warpAffine(image, warp, (width, height), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE)
        chunks.append(simulator.feed(moved, t_start + round(k * duration_us / num_moves)).events)
    return EventStream(np.concatenate(chunks), width, height)
