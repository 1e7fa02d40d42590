"""The simulator's parameters: contrast thresholds, sensor non-idealities, seed."""

from __future__ import annotations

from dataclasses import dataclass

from siamevent.config import StrictConfig
from siamevent.errors import ConfigError


@dataclass(frozen=True)
class SimulatorConfig(StrictConfig):
    """ESIM-style sensor model. The defaults describe an ideal, noise-free sensor.

    ``threshold_pos`` / ``threshold_neg`` are the ON / OFF contrast thresholds in
    log intensity (the paper uses 0.15 for both). ``threshold_sigma`` is the
    standard deviation of the per-pixel threshold mismatch, drawn once per pixel.
    ``refractory_us`` is the dead time after an event during which a pixel emits
    nothing. ``shot_noise_rate_hz`` is the rate of spurious events per pixel.
    ``log_eps`` keeps ``log(I + eps)`` finite on black pixels (I on a 0..255 scale).
    """

    threshold_pos: float = 0.15
    threshold_neg: float = 0.15
    threshold_sigma: float = 0.0
    refractory_us: int = 0
    shot_noise_rate_hz: float = 0.0
    log_eps: float = 1e-3
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("threshold_pos", "threshold_neg", "log_eps"):
            value = getattr(self, name)
            if not value > 0:
                raise ConfigError(f"SimulatorConfig.{name}: must be > 0, got {value!r}")
        for name in ("threshold_sigma", "refractory_us", "shot_noise_rate_hz"):
            value = getattr(self, name)
            if not value >= 0:
                raise ConfigError(f"SimulatorConfig.{name}: must be >= 0, got {value!r}")
