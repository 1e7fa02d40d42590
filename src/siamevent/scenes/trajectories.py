"""Smooth random image-plane trajectories, sampled at every render frame.

A trajectory is integrated from a random velocity (slowly wandering heading and
speed, times a stop envelope) and folded into an allowed interval, so objects
bounce off the borders instead of leaving the view, with continuous motion.
"""

from __future__ import annotations

import numpy as np

STOP_RAMP_US = 20_000


def fold(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Reflect ``values`` into ``[lo, hi]`` (a triangle wave), which keeps the motion continuous."""
    span = hi - lo
    if span <= 0:
        return np.full_like(values, (lo + hi) / 2.0, dtype=np.float64)
    wrapped = np.mod(values - lo, 2.0 * span)
    return lo + np.where(wrapped > span, 2.0 * span - wrapped, wrapped)


def smooth_signal(rng: np.random.Generator, times_s: np.ndarray, components: int = 3,
                  max_freq_hz: float = 1.5) -> np.ndarray:
    """A zero-mean sum of random low-frequency sinusoids, amplitude about one."""
    out = np.zeros_like(times_s, dtype=np.float64)
    for _ in range(components):
        freq = rng.uniform(0.1, max_freq_hz)
        phase = rng.uniform(0.0, 2.0 * np.pi)
        out += np.sin(2.0 * np.pi * freq * times_s + phase)
    return out / np.sqrt(components / 2.0)


def stop_envelope(times_us: np.ndarray, stops_us: list[tuple[int, int]]) -> np.ndarray:
    """1 while moving, 0 inside each ``[start, end]`` stop, with cosine ramps of STOP_RAMP_US outside."""
    envelope = np.ones(len(times_us), np.float64)
    for start, end in stops_us:
        before = (times_us > start - STOP_RAMP_US) & (times_us < start)
        after = (times_us > end) & (times_us < end + STOP_RAMP_US)
        envelope[(times_us >= start) & (times_us <= end)] = 0.0
        ramp_in = (times_us[before] - (start - STOP_RAMP_US)) / STOP_RAMP_US
        envelope[before] *= 0.5 * (1.0 + np.cos(np.pi * ramp_in))
        envelope[after] *= 0.5 * (1.0 - np.cos(np.pi * (times_us[after] - end) / STOP_RAMP_US))
    return envelope


def random_stops(rng: np.random.Generator, duration_us: int, max_stops: int = 2) -> list[tuple[int, int]]:
    """One or two non-overlapping stops of 10-25 % of the scene, inside its middle 70 %."""
    count = int(rng.integers(1, max_stops + 1))
    slots = np.linspace(0.15, 0.85, count + 1) * duration_us
    stops = []
    for k in range(count):
        slot = slots[k + 1] - slots[k]
        length = min(rng.uniform(0.10, 0.25) * duration_us, 0.8 * slot - 2 * STOP_RAMP_US)
        if length <= 0:
            continue
        start = slots[k] + STOP_RAMP_US + rng.uniform(0.0, slot - length - 2 * STOP_RAMP_US)
        stops.append((int(start), int(start + length)))
    return stops


def wandering_path(rng: np.random.Generator, times_us: np.ndarray, speed_px_s: float,
                   bounds: tuple[float, float, float, float], envelope: np.ndarray | None = None,
                   start: tuple[float, float] | None = None) -> np.ndarray:
    """``(n, 2)`` positions inside ``bounds = (x_lo, y_lo, x_hi, y_hi)``, moving at about ``speed_px_s``.

    ``times_us`` must be evenly spaced. With ``speed_px_s == 0`` the point stays at ``start``.
    """
    x_lo, y_lo, x_hi, y_hi = bounds
    if start is None:
        start = (rng.uniform(x_lo, max(x_lo, x_hi)), rng.uniform(y_lo, max(y_lo, y_hi)))
    dt = float(times_us[1] - times_us[0]) * 1e-6 if len(times_us) > 1 else 0.0
    if envelope is None:
        envelope = np.ones(len(times_us))
    # Heading and speed follow the motion clock, so after a stop the object sets off
    # the way it was going.
    clock_s = motion_clock(times_us, envelope) * 1e-6
    heading = rng.uniform(0.0, 2.0 * np.pi) + rng.uniform(0.3, 1.5) * smooth_signal(rng, clock_s)
    speed = speed_px_s * envelope * np.clip(1.0 + 0.3 * smooth_signal(rng, clock_s), 0.2, None)
    steps = np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=1) * dt
    # Integrate from the scene's t = 0 so the start point is where the object is at t = 0.
    zero = int(np.searchsorted(times_us, 0))
    offsets = np.cumsum(steps, axis=0)
    offsets -= offsets[zero] if zero < len(offsets) else 0.0
    path = np.empty_like(offsets)
    path[:, 0] = fold(start[0] + offsets[:, 0], x_lo, x_hi)
    path[:, 1] = fold(start[1] + offsets[:, 1], y_lo, y_hi)
    return path


def motion_clock(times_us: np.ndarray, envelope: np.ndarray) -> np.ndarray:
    """Time that runs only while the object moves (the integral of ``envelope``), 0 at t = 0."""
    dt = np.diff(times_us, prepend=times_us[0]).astype(np.float64)
    clock = np.cumsum(envelope * dt)
    zero = int(np.searchsorted(times_us, 0))
    return clock - (clock[zero] if zero < len(clock) else 0.0)


def scale_path(rng: np.random.Generator, clock_us: np.ndarray, max_change: float) -> np.ndarray:
    """A smooth scale factor within ``[1/(1+max_change), 1+max_change]``, 1 where ``clock_us`` is 0.

    Driven by a :func:`motion_clock`, so the size freezes while the object stops.
    """
    if max_change <= 0:
        return np.ones(len(clock_us), np.float64)
    # Evaluate at clock 0 too (first entry), so the scale can be pinned to 1 there.
    signal = smooth_signal(rng, np.concatenate([[0.0], clock_us * 1e-6]), components=2, max_freq_hz=0.8)
    signal = signal[1:] - signal[0]
    return np.exp(np.log1p(max_change) * np.tanh(signal))
