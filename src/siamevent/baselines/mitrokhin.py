"""Mitrokhin et al., "Event-based moving object detection and tracking" (IROS 2018), re-implemented.

There is no public code; this follows the paper's pipeline, one step per function:

1. **Global motion compensation.** A 4-parameter warp — image shift ``(vx, vy)``,
   expansion ``hz`` and rotation ``theta`` about the sensor centre, all in pixels (or
   pixels per pixel) per slice — moves every event of a time slice to the slice end:
   ``x' = x + (1 - tau) * u(x)`` with ``tau`` the event's normalised time and
   ``u(x) = (vx + hz (x - cx) - theta (y - cy), vy + hz (y - cy) + theta (x - cx))``.
   The paper minimises the number of pixels the warped events occupy together with
   the time-image gradient; we maximise the *event density* ``sum(C^2) / N^2`` of the
   Gaussian-smoothed count image ``C`` (a smooth surrogate of "fewer occupied pixels",
   the contrast-maximisation objective; events vote bilinearly so it is smooth), with
   Nelder-Mead warm-started from the previous slice's fit. A fit that raises the
   density by less than ``min_density_gain`` over no motion is rejected as noise.
   **Departure**: objective, optimiser and the rejection rule.
2. **Time image.** ``T(x)`` = mean normalised timestamp of the warped events per pixel,
   smoothed by normalised convolution so empty pixels do not create false edges.
3. **Segmentation.** Pixels whose time-image gradient ``|grad T|`` exceeds
   ``mean + k * std`` over the event pixels did not fit the global model: they are
   the independently moving ones. **Departure**: the paper's threshold is learnt from
   its data; ours is this adaptive rule.
4. **Clustering.** Connected components (8-neighbourhood) of the dilated mask; the
   paper clusters too, without fixing the method.
5. **Tracking.** A constant-velocity Kalman filter (``filterpy``) on the box
   ``(cx, cy, w, h)``; the clusters whose centres lie within a gate around the
   predicted centre are merged and the centre of their union is the measurement
   (**departure**: the size is carried, not measured, because the gradient flags an
   object's leading and trailing edges rather than its whole extent). **Departure** (``ego_motion_fallback``, on by
   default): when no cluster gates — the target does not move on its own, which the
   paper's detector cannot see at all — the measurement is the previous box carried
   by the fitted global motion, so a static object follows the camera's motion.
   With the fallback off, the filter only predicts, which is the paper's behaviour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from siamevent.config import StrictConfig
from siamevent.events import EventStream
from siamevent.geometry import check_box, clamp_box
from siamevent.tracking.base import EventTracker


@dataclass(frozen=True)
class MitrokhinConfig(StrictConfig):
    slice_us: int = 20_000
    max_fit_events: int = 4000
    min_fit_events: int = 50
    fit_iterations: int = 200
    min_density_gain: float = 0.02
    density_sigma: float = 1.0
    gradient_k: float = 2.0
    min_cluster_fraction: float = 0.05
    gate_factor: float = 1.0
    ego_motion_fallback: bool = True
    measurement_noise: float = 4.0
    process_noise: float = 1.0
    seed: int = 0


def warp_events(x, y, tau, params, center) -> tuple[np.ndarray, np.ndarray]:
    """Move events to the slice end along the 4-parameter global flow ``params`` = (vx, vy, hz, theta)."""
    vx, vy, hz, theta = params
    cx, cy = center
    dx, dy = x - cx, y - cy
    lag = 1.0 - tau
    return x + lag * (vx + hz * dx - theta * dy), y + lag * (vy + hz * dy + theta * dx)


def global_flow_at(params, point, center) -> tuple[float, float]:
    """Image motion per slice of a static scene point under the global model."""
    vx, vy, hz, theta = params
    dx, dy = point[0] - center[0], point[1] - center[1]
    return vx + hz * dx - theta * dy, vy + hz * dy + theta * dx


def count_image(x, y, width: int, height: int, weights=None) -> np.ndarray:
    xi, yi = np.rint(x).astype(np.int64), np.rint(y).astype(np.int64)
    inside = (xi >= 0) & (xi < width) & (yi >= 0) & (yi < height)
    flat = yi[inside] * width + xi[inside]
    w = None if weights is None else np.asarray(weights)[inside]
    return np.bincount(flat, weights=w, minlength=width * height).reshape(height, width).astype(np.float64)


def bilinear_count_image(x, y, width: int, height: int) -> np.ndarray:
    """Counts with each event split over its four neighbours, so the density is smooth in the warp."""
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    total = np.zeros(width * height)
    for ox, oy, weight in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                           (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        xi, yi = x0 + ox, y0 + oy
        inside = (xi >= 0) & (xi < width) & (yi >= 0) & (yi < height)
        total += np.bincount(yi[inside] * width + xi[inside], weights=weight[inside], minlength=width * height)
    return total.reshape(height, width)


def event_density(x, y, tau, params, width, height, center, sigma) -> float:
    import cv2

    wx, wy = warp_events(x, y, tau, params, center)
    counts = cv2.GaussianBlur(bilinear_count_image(wx, wy, width, height), (0, 0), sigma)
    return float(np.sum(counts * counts)) / max(len(x), 1) ** 2


def fit_global_motion(x, y, tau, width, height, initial, iterations: int, sigma: float,
                      min_gain: float = 0.0, max_shift: float = 20.0) -> np.ndarray:
    """Maximise event density over (vx, vy, hz, theta); keep the better of warm and zero starts.

    Shifts are bounded by ``max_shift`` pixels per slice, and expansion and rotation
    so that they move the sensor border by at most as much.
    A fit whose density beats the no-motion warp by less than the relative ``min_gain``
    is noise on a flat objective (a nearly static camera): the zero warp is returned.
    """
    from scipy.optimize import minimize

    center = (width / 2.0, height / 2.0)

    def cost(params):
        return -event_density(x, y, tau, params, width, height, center, sigma)

    # Simplex steps in the units of each parameter: pixels for the shift, per-pixel for the rest.
    scale = np.array([2.0, 2.0, 2.0 / max(width, height), 2.0 / max(width, height)])
    # Bounded expansion and rotation: unbounded, contrast maximisation collapses every
    # event onto the centre (hz -> -1), the known degenerate optimum of this objective.
    span = max_shift / max(width, height)
    bounds = [(-max_shift, max_shift), (-max_shift, max_shift), (-span, span), (-span, span)]
    best = None
    for start in (np.clip(np.asarray(initial, dtype=np.float64), *np.array(bounds).T), np.zeros(4)):
        simplex = np.vstack([start] + [start + np.eye(4)[i] * scale[i] for i in range(4)])
        result = minimize(cost, start, method="Nelder-Mead", bounds=bounds,
                          options={"maxfev": iterations, "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-9})
        if best is None or result.fun < best.fun:
            best = result
        if not np.any(initial):
            break
    if -best.fun < -cost(np.zeros(4)) * (1.0 + min_gain):
        return np.zeros(4)
    return np.asarray(best.x, dtype=np.float64)


def time_image(x, y, tau, width, height) -> tuple[np.ndarray, np.ndarray]:
    """Mean normalised timestamp per pixel (normalised convolution) and the event-count mask."""
    import cv2

    counts = count_image(x, y, width, height)
    sums = count_image(x, y, width, height, weights=tau)
    mask = counts > 0
    smooth_sum = cv2.GaussianBlur(sums, (0, 0), 1.0)
    smooth_count = cv2.GaussianBlur(counts, (0, 0), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        image = np.where(smooth_count > 1e-6, smooth_sum / smooth_count, 0.0)
    return image, mask


def moving_pixel_mask(times: np.ndarray, mask: np.ndarray, k: float) -> np.ndarray:
    """Pixels whose time-image gradient is an outlier among the event pixels."""
    import cv2

    gx = cv2.Sobel(times, cv2.CV_64F, 1, 0, ksize=3)
    gy = cv2.Sobel(times, cv2.CV_64F, 0, 1, ksize=3)
    magnitude = np.hypot(gx, gy)
    values = magnitude[mask]
    if values.size < 10:
        return np.zeros_like(mask)
    return mask & (magnitude > values.mean() + k * values.std())


def cluster_boxes(moving: np.ndarray, min_area: float) -> list[tuple[float, float, float, float]]:
    """Bounding boxes of the connected components of the (dilated) moving-pixel mask."""
    import cv2

    dilated = cv2.dilate(moving.astype(np.uint8), np.ones((3, 3), np.uint8))
    count, _, stats, _ = cv2.connectedComponentsWithStats(dilated, connectivity=8)
    boxes = []
    for label in range(1, count):
        x, y, w, h, area = stats[label]
        if area >= min_area:
            boxes.append((float(x), float(y), float(w), float(h)))
    return boxes


def make_box_filter(box, process_noise: float, measurement_noise: float):
    from filterpy.kalman import KalmanFilter

    x, y, w, h = box
    kf = KalmanFilter(dim_x=6, dim_z=4)
    kf.F = np.eye(6)
    kf.F[0, 4] = kf.F[1, 5] = 1.0
    kf.H = np.zeros((4, 6))
    kf.H[:, :4] = np.eye(4)
    kf.x = np.array([x + w / 2, y + h / 2, w, h, 0.0, 0.0])
    kf.P = np.diag([4.0, 4.0, 4.0, 4.0, 25.0, 25.0])
    kf.Q = np.diag([1.0, 1.0, 0.25, 0.25, 1.0, 1.0]) * process_noise
    kf.R = np.eye(4) * measurement_noise
    return kf


class MitrokhinTracker(EventTracker):
    """Motion-compensation detector + Kalman filter; see the module docstring for the departures."""

    name = "mitrokhin"

    def __init__(self, config: MitrokhinConfig | None = None, **overrides):
        config = config or MitrokhinConfig()
        self.config = config.replace(**overrides) if overrides else config
        self._rng = np.random.default_rng(self.config.seed)
        self._params = np.zeros(4)
        self._kf = None
        self._box = None
        self._t_prev = None
        self.last_detections: list = []

    def window(self, stream: EventStream, t_prev: int, t_now: int) -> EventStream:
        return stream.slice_time_right_closed(t_now - self.config.slice_us, t_now)

    def init(self, events: EventStream, box, t_us: int) -> None:
        self._box = check_box(box)
        self._params = np.zeros(4)
        self._kf = make_box_filter(self._box, self.config.process_noise, self.config.measurement_noise)
        self._t_prev = int(t_us)

    def _slice_arrays(self, events: EventStream, t_us: int):
        t0 = t_us - self.config.slice_us
        x = events.x.astype(np.float64)
        y = events.y.astype(np.float64)
        tau = (events.t.astype(np.float64) - t0) / self.config.slice_us
        keep = np.arange(len(x))
        if len(x) > self.config.max_fit_events:
            keep = np.sort(self._rng.choice(len(x), self.config.max_fit_events, replace=False))
        # Integer coordinates make the zero warp look artificially sharp under bilinear
        # voting; a sub-pixel dither removes that lattice bias from the fit.
        dither = self._rng.uniform(-0.5, 0.5, size=(2, len(keep)))
        return x[keep] + dither[0], y[keep] + dither[1], tau[keep], x, y, tau

    def update(self, events: EventStream, t_us: int) -> tuple[float, float, float, float]:
        cfg = self.config
        step_fraction = (t_us - self._t_prev) / cfg.slice_us
        self._t_prev = int(t_us)
        width, height = events.width, events.height
        self._kf.predict()
        measurement = None
        self.last_detections = []
        if len(events) >= cfg.min_fit_events:
            fx, fy, ftau, x, y, tau = self._slice_arrays(events, t_us)
            self._params = fit_global_motion(fx, fy, ftau, width, height, self._params,
                                             cfg.fit_iterations, cfg.density_sigma, cfg.min_density_gain)
            center = (width / 2.0, height / 2.0)
            wx, wy = warp_events(x, y, tau, self._params, center)
            times, mask = time_image(wx, wy, tau, width, height)
            moving = moving_pixel_mask(times, mask, cfg.gradient_k)
            _, _, w, h = self._box
            self.last_detections = cluster_boxes(moving, cfg.min_cluster_fraction * w * h)
            measurement = self._associate(self.last_detections)
            if measurement is None and cfg.ego_motion_fallback:
                measurement = self._carry_by_global_motion(center, step_fraction)
        if measurement is not None:
            x, y, w, h = measurement
            self._kf.update(np.array([x + w / 2, y + h / 2, w, h]))
        cx, cy, w, h = self._kf.x[:4]
        self._box = clamp_box((cx - w / 2, cy - h / 2, max(w, 1.0), max(h, 1.0)), width, height)
        return self._box

    def _associate(self, detections):
        """The union of the clusters whose centres fall within the gate around the prediction.

        The time-image gradient flags an object's leading and trailing edges as separate
        slivers; their union, not the nearest sliver, spans the object.
        """
        cx, cy, w, h = self._kf.x[:4]
        gate = self.config.gate_factor * max(w, h)
        gated = [b for b in detections if np.hypot(b[0] + b[2] / 2 - cx, b[1] + b[3] / 2 - cy) < gate]
        if not gated:
            return None
        x0 = min(b[0] for b in gated)
        y0 = min(b[1] for b in gated)
        x1 = max(b[0] + b[2] for b in gated)
        y1 = max(b[1] + b[3] for b in gated)
        # Only the centre is measured: a union of edge slivers under-estimates the size.
        ucx, ucy = (x0 + x1) / 2, (y0 + y1) / 2
        return ucx - w / 2, ucy - h / 2, w, h

    def _carry_by_global_motion(self, center, step_fraction: float):
        x, y, w, h = self._box
        box_center = (x + w / 2, y + h / 2)
        ux, uy = global_flow_at(self._params, box_center, center)
        growth = 1.0 + self._params[2] * step_fraction
        nw, nh = w * growth, h * growth
        ncx, ncy = box_center[0] + ux * step_fraction, box_center[1] + uy * step_fraction
        return ncx - nw / 2, ncy - nh / 2, nw, nh
