"""N-merged blur: the average of N consecutive 240 fps frames (the paper's N-merged NfS).

Averaging N frames integrates the motion over N / 240 s, like a long exposure,
following DeblurGAN's synthetic blur.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from siamevent.errors import SimulationError


def _as_output(mean: np.ndarray, dtype: np.dtype) -> np.ndarray:
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        return np.clip(np.rint(mean), info.min, info.max).astype(dtype)
    return mean.astype(dtype)


def merge_frames(frames: Sequence[np.ndarray]) -> np.ndarray:
    """The pixel-wise mean of ``frames``, in the first frame's dtype (rounded for integers)."""
    if len(frames) == 0:
        raise SimulationError("merge_frames: got no frames; pass at least one")
    first = np.asarray(frames[0])
    total = np.zeros(first.shape, np.float64)
    for index, frame in enumerate(frames):
        frame = np.asarray(frame)
        if frame.shape != first.shape:
            raise SimulationError(
                f"merge_frames: frame {index} has shape {frame.shape}, frame 0 {first.shape}; "
                "merged frames must have the same size"
            )
        total += frame
    return _as_output(total / len(frames), first.dtype)


class RollingMerger:
    """Streaming N-merge: ``push`` each frame, ``merged()`` averages the last ``n`` pushed.

    A running sum over a ring buffer makes each step O(pixels), not O(n x pixels).
    Before ``n`` frames have arrived, ``merged()`` averages those there are.
    """

    def __init__(self, n: int):
        if int(n) < 1:
            raise SimulationError(f"RollingMerger: n must be >= 1, got {n}")
        self.n = int(n)
        self._ring: np.ndarray | None = None
        self._sum: np.ndarray | None = None
        self._dtype: np.dtype | None = None
        self._pushed = 0

    def __len__(self) -> int:
        return min(self._pushed, self.n)

    def push(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame)
        if self._ring is None:
            self._ring = np.zeros((self.n, *frame.shape), np.float64)
            self._sum = np.zeros(frame.shape, np.float64)
            self._dtype = frame.dtype
        elif frame.shape != self._ring.shape[1:]:
            raise SimulationError(
                f"RollingMerger: frame {self._pushed} has shape {frame.shape}, earlier frames "
                f"{self._ring.shape[1:]}; merged frames must have the same size"
            )
        slot = self._pushed % self.n
        self._sum -= self._ring[slot]
        self._ring[slot] = frame
        self._sum += self._ring[slot]
        self._pushed += 1
        if self._pushed % self.n == 0:
            # Re-sum once per cycle so floating-point drift cannot build up over long videos.
            self._sum = self._ring.sum(axis=0)

    def merged(self) -> np.ndarray:
        if self._pushed == 0:
            raise SimulationError("RollingMerger.merged: no frame pushed yet; push at least one")
        return _as_output(self._sum / len(self), self._dtype)
