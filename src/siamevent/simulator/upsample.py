"""Optical-flow frame upsampling: low-frame-rate video to ~240 fps before simulation.

The paper simulates NfS at 240 fps; at 10-30 fps ESIM's linear interpolation of
log intensity between frames smears moving edges into cross-fades (events bunch
at the frame times, and large motion leaves holes). Intermediate frames are
synthesised by bidirectional flow warping, as in Super SloMo (Jiang et al. 2018)
without the learned visibility maps: with forward flow F01 and backward flow F10,

    F_t0 = -(1 - t) t F01 + t^2 F10,    F_t1 = (1 - t)^2 F01 - t (1 - t) F10,
    I_t  = (1 - t) warp(I0, F_t0) + t warp(I1, F_t1).

Flow is computed on grayscale; colour frames are warped in colour.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import cv2
import numpy as np

from siamevent.errors import ConfigError, SimulationError
from siamevent.simulator.esim import to_grayscale

DEFAULT_UPSAMPLE_FPS = 240.0
FLOW_METHODS = ("dis", "farneback")


def should_upsample(fps: float, threshold: float = 100.0) -> bool:
    """Whether a video at ``fps`` is too slow to simulate directly (the paper's data is 240 fps)."""
    return float(fps) < float(threshold)


def _flow_input(frame: np.ndarray) -> np.ndarray:
    gray = to_grayscale(frame)
    if gray.dtype == np.uint8:
        return np.ascontiguousarray(gray)
    return np.clip(np.rint(gray), 0, 255).astype(np.uint8)


class _FlowEstimator:
    def __init__(self, method: str):
        if method not in FLOW_METHODS:
            raise ConfigError(f"upsample_frames: method {method!r} is not one of {list(FLOW_METHODS)}")
        self.method = method
        self._dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM) if method == "dis" else None

    def __call__(self, gray0: np.ndarray, gray1: np.ndarray) -> np.ndarray:
        if self._dis is not None:
            return self._dis.calc(gray0, gray1, None)
        return cv2.calcOpticalFlowFarneback(gray0, gray1, None, 0.5, 4, 21, 3, 5, 1.1, 0)


def _warp(frame: np.ndarray, flow: np.ndarray, grid_x: np.ndarray, grid_y: np.ndarray) -> np.ndarray:
    """Backward warp: out(p) = frame(p + flow(p)), bilinear, edges replicated."""
    return cv2.remap(frame, grid_x + flow[..., 0], grid_y + flow[..., 1],
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _interpolate(frame0: np.ndarray, frame1: np.ndarray, weights: Iterable[float],
                 flow_forward: np.ndarray, flow_backward: np.ndarray) -> Iterator[np.ndarray]:
    height, width = frame0.shape[:2]
    grid_x, grid_y = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    image0 = frame0.astype(np.float32)
    image1 = frame1.astype(np.float32)
    for t in weights:
        t = float(t)
        flow_t0 = (-(1.0 - t) * t) * flow_forward + (t * t) * flow_backward
        flow_t1 = ((1.0 - t) ** 2) * flow_forward + (-t * (1.0 - t)) * flow_backward
        blended = cv2.addWeighted(_warp(image0, flow_t0, grid_x, grid_y), 1.0 - t,
                                  _warp(image1, flow_t1, grid_x, grid_y), t, 0.0)
        if frame0.dtype.kind in "iu":
            info = np.iinfo(frame0.dtype)
            blended = np.clip(np.rint(blended), info.min, info.max)
        yield blended.astype(frame0.dtype)


def interpolate_between(frame0: np.ndarray, frame1: np.ndarray, weights: Iterable[float],
                        method: str = "dis") -> list[np.ndarray]:
    """Frames at interpolation weights ``t`` in (0, 1) between two frames of the same shape.

    Flow is computed on grayscale; the output has the input's dtype and channels.
    """
    frame0, frame1 = np.asarray(frame0), np.asarray(frame1)
    if frame0.shape != frame1.shape:
        raise SimulationError(
            f"interpolate_between: frames have shapes {frame0.shape} and {frame1.shape}; "
            "they must have the same size"
        )
    estimate_flow = _FlowEstimator(method)
    gray0, gray1 = _flow_input(frame0), _flow_input(frame1)
    flows = estimate_flow(gray0, gray1), estimate_flow(gray1, gray0)
    return list(_interpolate(frame0, frame1, weights, *flows))


def upsample_frames(
    frames: Iterable[np.ndarray],
    timestamps_us,
    target_fps: float = DEFAULT_UPSAMPLE_FPS,
    method: str = "dis",
) -> Iterator[tuple[np.ndarray, int, bool]]:
    """Yield ``(frame, t_us, is_original)``, with flow-interpolated frames between the originals.

    Each interval ``(t0, t1)`` is split into ``round((t1 - t0) * target_fps / 1e6)`` equal
    steps. Streaming: only the current pair of frames is held in memory.
    """
    if not target_fps > 0:
        raise ConfigError(f"upsample_frames: target_fps must be > 0, got {target_fps!r}")
    estimate_flow = _FlowEstimator(method)
    previous = previous_gray = previous_t = None
    stamps = iter(timestamps_us)
    for index, frame in enumerate(frames):
        try:
            t_us = int(next(stamps))
        except StopIteration:
            raise SimulationError(
                f"upsample_frames: frame {index} has no timestamp; pass one timestamp per frame"
            ) from None
        frame = np.asarray(frame)
        gray = _flow_input(frame)
        if previous is not None:
            if frame.shape != previous.shape:
                raise SimulationError(
                    f"upsample_frames: frame {index} has shape {frame.shape}, frame {index - 1} "
                    f"{previous.shape}; every frame of a video must have the same size"
                )
            span = t_us - previous_t
            if span <= 0:
                raise SimulationError(
                    f"upsample_frames: frame {index}: timestamp {t_us} us is not after the "
                    f"previous frame's {previous_t} us; frame timestamps must strictly increase"
                )
            steps = min(max(int(round(span * target_fps / 1e6)), 1), span)
            if steps > 1:
                weights = [k / steps for k in range(1, steps)]
                flows = estimate_flow(previous_gray, gray), estimate_flow(gray, previous_gray)
                for k, middle in enumerate(_interpolate(previous, frame, weights, *flows), 1):
                    yield middle, previous_t + int(round(k * span / steps)), False
        yield frame, t_us, True
        previous, previous_gray, previous_t = frame, gray, t_us
