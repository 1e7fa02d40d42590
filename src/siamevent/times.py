"""Update times: the regular schedule ``--every-ms`` asks for, shared by files, live streams and renders."""

from __future__ import annotations

import numpy as np

from siamevent.errors import TrackingError

#: most timestamps --every-ms may ask for (80 MB of int64): more is a mistyped interval, not a plan
MAX_EVERY_MS_TIMESTAMPS = 10_000_000


def every_ms_step_us(every_ms) -> int:
    """The update step of ``--every-ms`` in us, checked: positive, finite, at least 1 us once rounded."""
    try:
        every_ms = float(every_ms)
    except (TypeError, ValueError):
        raise TrackingError(f"--every-ms must be a number of milliseconds, got {every_ms!r}") from None
    if not np.isfinite(every_ms) or every_ms <= 0:
        raise TrackingError(f"--every-ms must be a positive, finite number of milliseconds, got {every_ms}")
    step = int(round(every_ms * 1000))
    if step <= 0:
        raise TrackingError(f"--every-ms {every_ms} rounds to 0 us; the finest interval is 0.001 ms (1 us)")
    return step


def timestamps_every(start_us: int, end_us: int, every_ms: float) -> np.ndarray:
    """``start, start + N ms, ...`` up to ``end_us`` (inclusive), as int64 us."""
    step = every_ms_step_us(every_ms)
    span_us = int(end_us) - int(start_us)
    if step > max(span_us, 0) + 1:
        # one box at the start: an interval longer than the whole recording
        return np.array([int(start_us)], dtype=np.int64)
    count = span_us // step + 1
    if count > MAX_EVERY_MS_TIMESTAMPS:
        raise TrackingError(
            f"--every-ms {every_ms} asks for {count:,} timestamps over {span_us / 1e6:.3f} s; "
            f"the limit is {MAX_EVERY_MS_TIMESTAMPS:,}: give a larger --every-ms"
        )
    return np.arange(int(start_us), int(end_us) + 1, step, dtype=np.int64)
