"""ESIM-style event simulation from intensity frames (Rebecq et al. 2018).

Each pixel keeps a reference log intensity. Between two frames the log intensity
``L = log(I + eps)`` is interpolated linearly in time; every time it crosses the
reference by ``+C_on`` (ON) or ``-C_off`` (OFF), an event is emitted at the
interpolated crossing time and the reference moves by one threshold.

The per-frame work is two parallel passes over the rows (log + upper-bound count,
then emission into per-row slots) and one counting sort by timestamp, all in numba.
"""

from __future__ import annotations

from collections.abc import Iterable

import numba
import numpy as np
from tqdm import tqdm

from siamevent.errors import SimulationError
from siamevent.events.container import EVENT_DTYPE, EventStream
from siamevent.simulator.config import SimulatorConfig

# Mismatched thresholds are clipped here: a zero or negative threshold would fire forever.
MIN_THRESHOLD = 0.01
# Above this frame interval (µs) the counting sort's histogram (8 bytes a µs) outweighs a
# comparison sort.
MAX_COUNTING_SORT_SPAN_US = 1 << 22
NEVER_US = -(1 << 62)
# Rows are split over threads only from this many pixels per thread. Below it one thread
# is faster on a busy machine: at 346x260 on the shared 2-core box, two OpenMP threads ran
# at 33-48 frames/s against 265-399 for one (bench_simulator.py --compare-threads), as
# each barrier waits for a descheduled peer.
PIXELS_PER_THREAD = 250_000
# Crossings are counted with this slack, in thresholds, so that a level reached exactly
# (e.g. a step back to where the reference started) is not lost to rounding.
CROSSING_SLACK = 1e-9


@numba.njit(cache=True, inline="always")
def _crossings_upper_bound(level, reference, thr_on, thr_off):
    delta = level - reference
    if delta > 0.0:
        return np.int64(np.floor(delta / thr_on + CROSSING_SLACK))
    if delta < 0.0:
        return np.int64(np.floor(-delta / thr_off + CROSSING_SLACK))
    return np.int64(0)


@numba.njit(cache=True, parallel=True)
def _log_and_count(frame, log_eps, reference, thr_on, thr_off, log_new, row_counts):
    """Store log(frame + eps) and count, per row, the crossings ignoring the refractory period."""
    height, width = frame.shape
    for y in numba.prange(height):
        count = 0
        for x in range(width):
            level = np.log(np.float64(frame[y, x]) + log_eps)
            log_new[y, x] = level
            count += _crossings_upper_bound(level, reference[y, x], thr_on[y, x], thr_off[y, x])
        row_counts[y] = count


@numba.njit(cache=True, parallel=True)
def _lookup_log_and_count(frame, log_table, reference, thr_on, thr_off, log_new, row_counts):
    """As :func:`_log_and_count` for 8-bit frames, with log(I + eps) from a 256-entry table."""
    height, width = frame.shape
    for y in numba.prange(height):
        count = 0
        for x in range(width):
            level = log_table[frame[y, x]]
            log_new[y, x] = level
            count += _crossings_upper_bound(level, reference[y, x], thr_on[y, x], thr_off[y, x])
        row_counts[y] = count


@numba.njit(cache=True, parallel=True)
def _emit(log_old, log_new, reference, thr_on, thr_off, last_event_us, t0, t1, refractory_us,
          row_offsets, xs, ys, ts, ps, row_written):
    """Write each row's events into its slot; move references; apply the refractory period."""
    height, width = log_new.shape
    span = t1 - t0
    for y in numba.prange(height):
        slot = row_offsets[y]
        for x in range(width):
            new = log_new[y, x]
            ref = reference[y, x]
            delta = new - ref
            if delta > 0.0:
                step = thr_on[y, x]
                crossings = np.int64(np.floor(delta / step + CROSSING_SLACK))
                polarity = 1
            elif delta < 0.0:
                step = -thr_off[y, x]
                crossings = np.int64(np.floor(-delta / thr_off[y, x] + CROSSING_SLACK))
                polarity = 0
            else:
                continue
            if crossings == 0:
                continue
            old = log_old[y, x]
            change = new - old
            last = last_event_us[y, x]
            for k in range(1, crossings + 1):
                if change != 0.0:
                    frac = (ref + k * step - old) / change
                    frac = min(max(frac, 0.0), 1.0)
                else:
                    frac = 1.0
                t = t0 + np.int64(frac * span + 0.5)
                t = min(max(t, t0 + 1), t1)
                # Crossings inside the dead time are lost: the reference still follows the light.
                if refractory_us > 0 and t - last < refractory_us:
                    continue
                xs[slot] = x
                ys[slot] = y
                ts[slot] = t
                ps[slot] = polarity
                slot += 1
                last = t
            last_event_us[y, x] = last
            reference[y, x] = ref + crossings * step
        row_written[y] = slot - row_offsets[y]


@numba.njit(cache=True)
def _counting_sort_by_time(xs, ys, ts, ps, seg_starts, seg_counts, t0, span, out_x, out_y, out_t, out_p):
    """Stable sort of the segments' events by t in (t0, t0 + span], into the output fields."""
    bins = np.zeros(span + 2, np.int64)
    for s in range(seg_starts.shape[0]):
        for j in range(seg_starts[s], seg_starts[s] + seg_counts[s]):
            bins[ts[j] - t0 + 1] += 1
    for b in range(1, span + 2):
        bins[b] += bins[b - 1]
    for s in range(seg_starts.shape[0]):
        for j in range(seg_starts[s], seg_starts[s] + seg_counts[s]):
            key = ts[j] - t0
            pos = bins[key]
            bins[key] = pos + 1
            out_x[pos] = xs[j]
            out_y[pos] = ys[j]
            out_t[pos] = ts[j]
            out_p[pos] = ps[j]


def to_grayscale(frame: np.ndarray) -> np.ndarray:
    """A 2-D intensity image (0..255 scale) from a grayscale, BGR or BGRA frame; dtype is kept."""
    arr = np.asarray(frame)
    if arr.ndim == 2:
        return arr
    if arr.ndim == 3 and arr.shape[2] == 1:
        return arr[:, :, 0]
    if arr.ndim == 3 and arr.shape[2] in (3, 4):
        if arr.dtype in (np.uint8, np.uint16, np.float32):
            import cv2

            code = cv2.COLOR_BGR2GRAY if arr.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
            return cv2.cvtColor(arr, code)
        blue, green, red = (arr[:, :, c].astype(np.float64) for c in range(3))
        return 0.114 * blue + 0.587 * green + 0.299 * red
    raise SimulationError(
        f"to_grayscale: expected an (H, W), (H, W, 1), (H, W, 3) BGR or (H, W, 4) BGRA frame, "
        f"got shape {arr.shape}"
    )


class EventSimulator:
    """Streaming simulator: ``feed(frame, t_us)`` returns the events in ``(t_prev, t_us]``.

    The first frame only sets the per-pixel reference levels and returns no events.
    """

    def __init__(self, width: int, height: int, config: SimulatorConfig = SimulatorConfig()):
        if int(width) <= 0 or int(height) <= 0:
            raise SimulationError(f"EventSimulator: sensor size must be positive, got {width}x{height}")
        self.width = int(width)
        self.height = int(height)
        self.config = config
        self._rng = np.random.default_rng(config.seed)
        shape = (self.height, self.width)
        self._thr_on = self._pixel_thresholds(config.threshold_pos, shape)
        self._thr_off = self._pixel_thresholds(config.threshold_neg, shape)
        self._reference = np.zeros(shape, np.float64)
        self._log_old = np.zeros(shape, np.float64)
        self._log_new = np.zeros(shape, np.float64)
        self._last_event_us = np.full(shape, NEVER_US, np.int64)
        self._log_table = np.log(np.arange(256, dtype=np.float64) + config.log_eps)
        self._row_counts = np.zeros(self.height, np.int64)
        self._row_written = np.zeros(self.height, np.int64)
        self.frames_fed = 0
        self.t_last_us: int | None = None
        self._max_threads = max(1, (self.width * self.height) // PIXELS_PER_THREAD)

    def _pixel_thresholds(self, nominal: float, shape: tuple[int, int]) -> np.ndarray:
        if self.config.threshold_sigma == 0:
            return np.full(shape, nominal, np.float64)
        drawn = nominal + self.config.threshold_sigma * self._rng.standard_normal(shape)
        return np.maximum(drawn, MIN_THRESHOLD)

    def _check_frame(self, frame: np.ndarray, t_us: int) -> np.ndarray:
        index = self.frames_fed
        arr = np.asarray(frame)
        if arr.ndim != 2:
            raise SimulationError(
                f"frame {index}: expected a 2-D grayscale array, got shape {arr.shape}; "
                "convert colour frames with siamevent.simulator.to_grayscale"
            )
        if arr.shape != (self.height, self.width):
            raise SimulationError(
                f"frame {index}: size {arr.shape[1]}x{arr.shape[0]} differs from the simulator's "
                f"{self.width}x{self.height}; every frame of a stream must have the same size"
            )
        if self.t_last_us is not None and t_us <= self.t_last_us:
            raise SimulationError(
                f"frame {index}: timestamp {t_us} us is not after the previous frame's "
                f"{self.t_last_us} us; frame timestamps must strictly increase"
            )
        if arr.dtype not in (np.uint8, np.uint16, np.float32, np.float64):
            arr = arr.astype(np.float64)
        if arr.dtype.kind == "f" and not (np.isfinite(arr).all() and arr.min() >= 0):
            raise SimulationError(
                f"frame {index}: intensities must be finite and >= 0 (0..255 scale); "
                f"got values in [{np.nanmin(arr)}, {np.nanmax(arr)}]"
            )
        return np.ascontiguousarray(arr)

    def feed(self, frame: np.ndarray, t_us: int) -> EventStream:
        """Advance to ``frame`` taken at ``t_us``; return the events in ``(t_prev, t_us]``, sorted by t."""
        t_us = int(t_us)
        arr = self._check_frame(frame, t_us)
        cfg = self.config
        if self.t_last_us is None:
            np.log(arr.astype(np.float64) + cfg.log_eps, out=self._log_old)
            self._reference[:] = self._log_old
            self.frames_fed, self.t_last_us = 1, t_us
            return EventStream.empty(self.width, self.height)

        outer_threads = numba.get_num_threads()
        numba.set_num_threads(min(self._max_threads, outer_threads))
        try:
            events = self._advance(arr, t_us)
        finally:
            numba.set_num_threads(outer_threads)
        self._log_old, self._log_new = self._log_new, self._log_old
        self.frames_fed += 1
        self.t_last_us = t_us
        return EventStream(events, self.width, self.height)

    def _advance(self, arr: np.ndarray, t_us: int) -> np.ndarray:
        """Emit the events from the last frame to ``arr``; leave the new log image in ``_log_new``."""
        cfg = self.config
        t0, span = self.t_last_us, t_us - self.t_last_us
        if arr.dtype == np.uint8:
            _lookup_log_and_count(arr, self._log_table, self._reference, self._thr_on, self._thr_off,
                                  self._log_new, self._row_counts)
        else:
            _log_and_count(arr, cfg.log_eps, self._reference, self._thr_on, self._thr_off,
                           self._log_new, self._row_counts)
        num_noise = 0
        if cfg.shot_noise_rate_hz > 0:
            expected = cfg.shot_noise_rate_hz * span * 1e-6 * self.width * self.height
            num_noise = int(self._rng.poisson(expected))
        upper = int(self._row_counts.sum())
        row_offsets = np.zeros(self.height + 1, np.int64)
        np.cumsum(self._row_counts, out=row_offsets[1:])
        xs = np.empty(upper + num_noise, np.uint16)
        ys = np.empty(upper + num_noise, np.uint16)
        ts = np.empty(upper + num_noise, np.int64)
        ps = np.empty(upper + num_noise, np.uint8)
        _emit(self._log_old, self._log_new, self._reference, self._thr_on, self._thr_off,
              self._last_event_us, t0, t_us, int(cfg.refractory_us), row_offsets, xs, ys, ts, ps,
              self._row_written)
        if num_noise:
            # Noise fires independently of the signal path: it moves no reference level.
            xs[upper:] = self._rng.integers(0, self.width, num_noise)
            ys[upper:] = self._rng.integers(0, self.height, num_noise)
            ts[upper:] = t0 + 1 + self._rng.integers(0, span, num_noise)
            ps[upper:] = self._rng.integers(0, 2, num_noise)
        seg_starts = row_offsets.copy()
        seg_starts[-1] = upper
        seg_counts = np.append(self._row_written, num_noise)
        return self._sorted_events(xs, ys, ts, ps, seg_starts, seg_counts, t0, span)

    @staticmethod
    def _sorted_events(xs, ys, ts, ps, seg_starts, seg_counts, t0, span) -> np.ndarray:
        total = int(seg_counts.sum())
        events = np.empty(total, EVENT_DTYPE)
        if total == 0:
            return events
        if span <= MAX_COUNTING_SORT_SPAN_US:
            _counting_sort_by_time(xs, ys, ts, ps, seg_starts, seg_counts, t0, span,
                                   events["x"], events["y"], events["t"], events["p"])
            return events
        keep = np.concatenate([np.arange(s, s + c) for s, c in zip(seg_starts, seg_counts)])
        order = keep[np.argsort(ts[keep], kind="stable")]
        events["x"], events["y"], events["t"], events["p"] = xs[order], ys[order], ts[order], ps[order]
        return events


def simulate_frames(
    frames: Iterable[np.ndarray],
    timestamps_us,
    width: int | None = None,
    height: int | None = None,
    config: SimulatorConfig = SimulatorConfig(),
    progress: bool = False,
) -> EventStream:
    """Simulate a whole frame sequence; colour frames are converted with :func:`to_grayscale`.

    ``width`` / ``height`` default to the first frame's size.
    """
    timestamps = [int(t) for t in timestamps_us]
    chunks: list[np.ndarray] = []
    simulator: EventSimulator | None = None
    frame_iter = iter(frames)
    for index, t_us in enumerate(tqdm(timestamps, desc="simulate", unit="frame", disable=not progress)):
        try:
            frame = next(frame_iter)
        except StopIteration:
            raise SimulationError(
                f"simulate_frames: {len(timestamps)} timestamps but only {index} frames; "
                "pass one timestamp per frame"
            ) from None
        gray = to_grayscale(frame)
        if simulator is None:
            frame_height, frame_width = gray.shape
            simulator = EventSimulator(width or frame_width, height or frame_height, config)
        chunks.append(simulator.feed(gray, t_us).events)
    if next(frame_iter, None) is not None:
        raise SimulationError(
            f"simulate_frames: more frames than the {len(timestamps)} timestamps; "
            "pass one timestamp per frame"
        )
    if simulator is None:
        raise SimulationError("simulate_frames: got no frames; pass at least two frames")
    events = np.concatenate(chunks) if chunks else np.empty(0, EVENT_DTYPE)
    return EventStream(events, simulator.width, simulator.height)
