"""An online discriminative correlation filter on the Siamese search features.

The Siamese template is fixed (or blended slowly): it scores how much a place looks like the
first view of the target, and never learns which background patterns of *this* video are not
the target. A correlation filter learnt online on the search features does (MOSSE, Bolme et al.
2010; its multi-channel form of DSST, Danelljan et al. 2014, and CFNet's filters on deep
features, Valmadre et al. 2017). CSRT, a filter of this family on the frames, beats SiamFC on the
test videos of this project (docs/results.md), which is why it is worth mixing in.

Each located update adds one sample: the winning scale's ``(C, F, F)`` search features, Hann
windowed, with a Gaussian label at the located target's place on the feature grid. The filter is
the running ridge-regression solution in the Fourier domain,

    A_c <- (1 - rate) A_c + rate Y conj(X_c),   B <- (1 - rate) B + rate sum_c |X_c|^2,

the first sample setting A and B, and the response to new features X is ``ifft2(sum_c A_c X_c / (B + lambda))`` (real spectra, ``rfft2``), read on the
Siamese response grid (cell ``j`` of an ``R x R`` response sits at feature cell ``j + (F - R) / 2``).
"""

from __future__ import annotations

import numpy as np

#: ridge regulariser, relative to the mean spectral energy of the samples so far
REGULARISATION = 1e-2
#: the label's standard deviation as a fraction of sqrt(width x height) of the target (KCF's output_sigma_factor)
SIGMA_FACTOR = 0.1
#: the smallest label standard deviation, in feature cells
MIN_SIGMA_CELLS = 0.5


class OnlineCorrelationFilter:
    """``response(features, size)`` once trained; ``update(features, position, target_cells)`` per update."""

    def __init__(self, rate: float):
        if not 0.0 < rate <= 1.0:
            raise ValueError(f"rate must lie in (0, 1], got {rate}")
        self.rate = float(rate)
        self.samples = 0
        self._numerator = self._denominator = self._hann = None

    def _spectrum(self, features: np.ndarray) -> np.ndarray:
        features = np.asarray(features, dtype=np.float32)
        if features.ndim != 3 or features.shape[1] != features.shape[2]:
            raise ValueError(f"features must be (C, F, F), got {features.shape}")
        if self._hann is None or self._hann.shape[0] != features.shape[1]:
            side = np.hanning(features.shape[1] + 2)[1:-1].astype(np.float32)
            self._hann = np.outer(side, side)
        windowed = features * self._hann
        # per-sample energy normalisation: event windows differ in density by an order of magnitude
        windowed /= float(np.sqrt(np.mean(windowed ** 2))) + 1e-8
        # real features: half the spectrum holds all of it
        return np.fft.rfft2(windowed)

    def update(self, features: np.ndarray, position, target_cells) -> None:
        """Add the sample ``features`` whose target is centred at feature cell ``position``
        ``(row, col)`` (fractional), ``target_cells = (width, height)`` in feature cells."""
        spectrum = self._spectrum(features)
        side = spectrum.shape[-2]
        sigma = max(SIGMA_FACTOR * float(np.sqrt(max(target_cells[0], 1e-6) * max(target_cells[1], 1e-6))),
                    MIN_SIGMA_CELLS)
        grid = np.arange(side, dtype=np.float64)
        # circular distances, so a target near the border still has a whole Gaussian
        rows = _circular(grid - position[0], side)
        cols = _circular(grid - position[1], side)
        label = np.exp(-0.5 * (rows[:, None] ** 2 + cols[None, :] ** 2) / sigma ** 2)
        numerator = np.fft.rfft2(label)[None] * np.conj(spectrum)
        denominator = np.sum(np.abs(spectrum) ** 2, axis=0)
        if self._numerator is None:
            self._numerator, self._denominator = numerator, denominator
        else:
            self._numerator = (1.0 - self.rate) * self._numerator + self.rate * numerator
            self._denominator = (1.0 - self.rate) * self._denominator + self.rate * denominator
        self.samples += 1

    def response(self, features: np.ndarray, response_size: int) -> np.ndarray:
        """The filter's ``(R, R)`` response to ``features`` on the Siamese response grid."""
        if self._numerator is None:
            raise ValueError("the filter has no sample yet: call update() first")
        spectrum = self._spectrum(features)
        side = spectrum.shape[-2]
        # the tiny floor keeps samples without any energy (all-zero features) from dividing by 0
        regularised = self._denominator + REGULARISATION * _full_spectrum_mean(self._denominator, side) + 1e-12
        full = np.fft.irfft2(np.sum(self._numerator * spectrum, axis=0) / regularised, s=(side, side))
        return _on_response_grid(full.astype(np.float32), response_size)


def _full_spectrum_mean(half: np.ndarray, side: int) -> float:
    """The mean over the whole ``(side, side)`` spectrum of a real signal, from its ``rfft2`` half:
    every column but the first (and, for an even side, the last) stands for two."""
    weights = np.full(half.shape[-1], 2.0)
    weights[0] = 1.0
    if side % 2 == 0:
        weights[-1] = 1.0
    return float(np.sum(half * weights) / (side * side))


def _circular(offsets: np.ndarray, side: int) -> np.ndarray:
    return (offsets + side / 2.0) % side - side / 2.0


def _on_response_grid(full: np.ndarray, response_size: int) -> np.ndarray:
    """``full (F, F)`` read at feature cells ``j + (F - R) / 2``, ``j = 0 .. R - 1``."""
    offset = (full.shape[0] - response_size) / 2.0
    low = int(np.floor(offset))
    if offset == low:
        return full[low:low + response_size, low:low + response_size]
    rows = 0.5 * (full[low:low + response_size] + full[low + 1:low + 1 + response_size])
    return 0.5 * (rows[:, low:low + response_size] + rows[:, low + 1:low + 1 + response_size])
