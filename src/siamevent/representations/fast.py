"""Numba fast paths: the same embeddings as the torch modules, straight from NumPy arrays.

Each embedding runs in one pass over the events. Large inputs are split into
one chunk per thread: the first chunk accumulates straight into the
``(C, H, W)`` output and every other chunk into a private partial of the same
shape. Each chunk zeroes and writes only the planes its time range can reach,
and a final pass copies or adds just those planes into the output (the time
surface takes their maximum instead); time-sorted chunks share only the bins
at their boundary, so that pass is small. Small
inputs (a tracker's crop) use one chunk and touch no memory beyond the output.

Equality with the modules: the fast paths use the same float64 time
normalisation, the same float32 kernel arithmetic and float32 accumulation, so
they agree with ``module.forward`` up to float32 summation order (counts are
exact). A learned EST kernel is interpolated from
:meth:`EventSpikeTensor.kernel_table`; see :class:`KernelTable` for its error.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numba as nb
import numpy as np
from numba import types
from numba.extending import overload

from siamevent.errors import ConfigError, EventValidationError
from siamevent.representations.images import DECAY_TAU_US, SURFACE_DECAY
from siamevent.representations.kernels import KernelTable
from siamevent.representations.registry import REPRESENTATIONS

#: below this many events per thread, a second thread costs more than it saves
MIN_EVENTS_PER_THREAD = 32768
#: events per batch of the EST kernel: its staging arrays (16 bytes an event) stay in L1
EST_BATCH = 512

_pool: ThreadPoolExecutor | None = None
_pool_lock = threading.Lock()


def num_threads() -> int:
    """Threads the fast paths use: numba's current setting (``numba.set_num_threads``,
    capped by ``NUMBA_NUM_THREADS``), so one knob governs both."""
    return max(1, int(nb.get_num_threads()))


def _run_chunks(function, bounds, args_for):
    """Run ``function(*args_for(c, start, stop))`` per chunk; chunk 0 in the calling thread.

    The kernels are ``nogil`` numba functions on plain threads rather than
    ``parallel=True`` prange loops: on a shared, oversubscribed machine numba's
    OpenMP layer spin-waits at every barrier and ran slower than a single
    thread (docs/performance.md); plain threads degrade gracefully instead.
    """
    global _pool
    if len(bounds) == 1:
        return [function(*args_for(0, *bounds[0]))]
    with _pool_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(max_workers=num_threads(), thread_name_prefix="siamevent-embed")
    futures = [_pool.submit(function, *args_for(c, *b)) for c, b in enumerate(bounds) if c]
    first = function(*args_for(0, *bounds[0]))
    return [first] + [f.result() for f in futures]


def _split(n: int, parts: int) -> list[tuple[int, int]]:
    step = -(-n // parts)
    return [(c * step, min(n, (c + 1) * step)) for c in range(parts) if c * step < n]


@nb.njit(cache=True, nogil=True)
def _time_range(t, start, stop):
    low, high = np.inf, -np.inf
    for i in range(start, stop):
        value = np.float64(t[i])
        low = min(low, value)
        high = max(high, value)
    return low, high


@nb.njit(cache=True, nogil=True)
def _integer_time_range(t, start, stop):
    # min/max on the integers vectorises, a float conversion per event does not;
    # converting the extremes afterwards gives the same result since the conversion is monotone
    low, high = t[start], t[start]
    for i in range(start, stop):
        low = min(low, t[i])
        high = max(high, t[i])
    return np.float64(low), np.float64(high)


def _grid_index(value, size):
    """Pixel index ``floor(value)`` when it lies in ``[0, size)``, else -1 (NaN included)."""
    as_float = float(value)
    return int(as_float) if 0.0 <= as_float < size else -1


@overload(_grid_index, jit_options={"cache": True})
def _grid_index_overload(value, size):
    # integer coordinates skip the float round trip; this is the common, hot case
    if isinstance(value, types.Integer):
        def integer_index(value, size):
            index = np.int64(value)
            return index if index >= 0 and index < size else -1
        return integer_index

    def float_index(value, size):
        # NaN fails both comparisons; for value >= 0 truncation is floor
        as_float = np.float64(value)
        return np.int64(as_float) if as_float >= 0.0 and as_float < size else -1
    return float_index


@nb.njit(cache=True, nogil=True)
def _in_window(t, t0, t1):
    """t0 <= t <= t1, False for NaN."""
    return t >= t0 and t <= t1


@nb.njit(cache=True, nogil=True)
def _inverse_span(t0, t1):
    """1 / (t1 - t0), 0 for a zero-length window so every event maps to time 0."""
    return 1.0 / (t1 - t0) if t1 > t0 else 0.0


@nb.njit(cache=True, nogil=True)
def _normalised_time(time64, t0, inverse_span):
    return np.float32((time64 - t0) * inverse_span)


@nb.njit(cache=True, nogil=True)
def _trilinear_first_bin(time, slope, bins):
    """The lower of the two bins whose trilinear weight may be non-zero at ``time``."""
    return min(np.int64(time * slope), bins - 2)


@nb.njit(cache=True, nogil=True)
def _table_position(time, nodes_per_unit):
    # offset u = time - k/(B-1) sits at node position (u + 1) * nodes_per_unit, so all
    # bins share one fractional part and bin k is ``resolution`` nodes left of bin k-1
    position = (np.float64(time) + 1.0) * nodes_per_unit
    node = np.int64(position)
    return node, position - node


@nb.njit(cache=True, nogil=True)
def _table_bins(node, bins, resolution, support_low, support_high):
    """Bins k whose node ``node - k * resolution`` has a non-zero cell: [first, stop)."""
    # the cell [j, j + 1] is non-zero when j + 1 >= support_low and j <= support_high
    first = max(0, -((support_high - node) // resolution))
    stop = min(bins, (node + 1 - support_low) // resolution + 1)
    return first, stop


@nb.njit(cache=True, nogil=True)
def _zero_planes(buffer, planes):
    for channel in range(buffer.shape[0]):
        if planes[channel]:
            buffer[channel] = 0.0


@nb.njit(cache=True, nogil=True)
def _est_trilinear(x, y, t, p, start, stop, t0, t1, bins, planes, buffer):
    _, height, width = buffer.shape
    _zero_planes(buffer, planes)
    # flat unsigned indices: no negative-index wraparound test per write
    flat = buffer.reshape(-1)
    plane = np.uint64(height * width)
    slope = np.float32(bins - 1)
    inverse_span = _inverse_span(t0, t1)
    indices = np.empty(EST_BATCH, np.uint64)
    lower_values = np.empty(EST_BATCH, np.float32)
    upper_values = np.empty(EST_BATCH, np.float32)
    for batch_start in range(start, stop, EST_BATCH):
        count = min(EST_BATCH, stop - batch_start)
        # branch-free, so this loop compiles to SIMD; the scatter below cannot
        for j in range(count):
            i = batch_start + j
            column = _grid_index(x[i], width)
            row = _grid_index(y[i], height)
            time64 = np.float64(t[i])
            inside = (column >= 0) & (row >= 0) & _in_window(time64, t0, t1)
            time = _normalised_time(time64, t0, inverse_span) if inside else np.float32(0.0)
            # only the two bins around the event have a non-zero trilinear weight; their
            # centres k / (B-1) are divided out here as the module does, bit for bit
            first = _trilinear_first_bin(time, slope, bins)
            lower_weight = np.float32(1.0) - slope * abs(time - np.float32(first) / slope)
            upper_weight = np.float32(1.0) - slope * abs(time - np.float32(first + 1) / slope)
            index = np.uint64(first + bins * np.int64(p[i] > 0)) * plane + np.uint64(row * width + column)
            # a dropped event adds time 0 (so +0.0) to element 0, which leaves every value as it was
            indices[j] = index if inside else np.uint64(0)
            lower_values[j] = time * max(lower_weight, np.float32(0.0))
            upper_values[j] = time * max(upper_weight, np.float32(0.0))
        for j in range(count):
            index = indices[j]
            flat[index] += lower_values[j]
            flat[index + plane] += upper_values[j]


@nb.njit(cache=True, nogil=True)
def _event_cell(x, y, t, i, width, height, t0, t1):
    """``(row, column, time)`` of event ``i``; row -1 when it falls off the grid or outside the window."""
    column = _grid_index(x[i], width)
    row = _grid_index(y[i], height)
    time64 = np.float64(t[i])
    if column < 0 or row < 0 or not _in_window(time64, t0, t1):
        return -1, -1, time64
    return row, column, time64


@nb.njit(cache=True, nogil=True)
def _est_table(x, y, t, p, start, stop, t0, t1, bins, table, resolution, support_low, support_high,
               planes, buffer):
    _, height, width = buffer.shape
    _zero_planes(buffer, planes)
    nodes_per_unit = (bins - 1) * resolution
    inverse_span = _inverse_span(t0, t1)
    for i in range(start, stop):
        row, column, time64 = _event_cell(x, y, t, i, width, height, t0, t1)
        if row < 0:
            continue
        time = _normalised_time(time64, t0, inverse_span)
        node, frac = _table_position(time, nodes_per_unit)
        offset = bins * np.int64(p[i] > 0)
        first, stop_bin = _table_bins(node, bins, resolution, support_low, support_high)
        for k in range(first, stop_bin):
            j = node - k * resolution
            value = table[j] + frac * (table[j + 1] - table[j])
            buffer[offset + k, row, column] += time * np.float32(value)


@nb.njit(cache=True, nogil=True)
def _voxel_scaled(time64, t0, span, bins):
    # tonic's exact expression, division included, so bin edges round the same way
    return bins * (time64 - t0) / span if span > 0 else 0.0


@nb.njit(cache=True, nogil=True)
def _voxel(x, y, t, p, start, stop, t0, t1, bins, planes, buffer):
    _, height, width = buffer.shape
    _zero_planes(buffer, planes)
    span = t1 - t0
    for i in range(start, stop):
        row, column, time64 = _event_cell(x, y, t, i, width, height, t0, t1)
        if row < 0:
            continue
        scaled = _voxel_scaled(time64, t0, span, bins)
        if scaled >= bins:
            continue
        lower = np.int64(scaled)
        frac = scaled - lower
        sign = 1.0 if p[i] > 0 else -1.0
        buffer[lower, row, column] += np.float32(sign * (1.0 - frac))
        if lower + 1 < bins:
            buffer[lower + 1, row, column] += np.float32(sign * frac)


@nb.njit(cache=True, nogil=True)
def _count(x, y, t, p, start, stop, t0, t1, by_polarity, planes, buffer):
    _, height, width = buffer.shape
    _zero_planes(buffer, planes)
    for i in range(start, stop):
        row, column, _ = _event_cell(x, y, t, i, width, height, t0, t1)
        if row < 0:
            continue
        channel = np.int64(p[i] > 0) if by_polarity else 0
        buffer[channel, row, column] += np.float32(1.0)


@nb.njit(cache=True, nogil=True)
def _surface(x, y, t, p, start, stop, t0, t1, decay, planes, buffer):
    """The time surface: per pixel and polarity, the largest exp(-decay (1 - tau)) of its events."""
    _, height, width = buffer.shape
    _zero_planes(buffer, planes)
    inverse_span = _inverse_span(t0, t1)
    for i in range(start, stop):
        row, column, time64 = _event_cell(x, y, t, i, width, height, t0, t1)
        if row < 0:
            continue
        value = np.float32(np.exp(-decay * (1.0 - (time64 - t0) * inverse_span)))
        channel = np.int64(p[i] > 0)
        if value > buffer[channel, row, column]:
            buffer[channel, row, column] = value


@nb.njit(cache=True, nogil=True)
def _decay(x, y, t, p, start, stop, t0, t1, tau, planes, buffer):
    """The leaky integration: per pixel and polarity, the sum of exp(-(t1 - t) / tau) of its events."""
    _, height, width = buffer.shape
    _zero_planes(buffer, planes)
    for i in range(start, stop):
        row, column, time64 = _event_cell(x, y, t, i, width, height, t0, t1)
        if row < 0:
            continue
        channel = np.int64(p[i] > 0)
        buffer[channel, row, column] += np.float32(np.exp(-np.float32(t1 - time64) / np.float32(tau)))


@nb.njit(cache=True, nogil=True)
def _reached_bins(kind, low, high, t0, t1, bins, resolution, support_low, support_high):
    """The bins [first, stop) that events with times in [low, high] can write to.

    Uses the kernels' own helpers, so the bounds round exactly as the kernels do;
    every function involved is monotone in time, so the extremes bound every event.
    """
    low, high = max(low, t0), min(high, t1)
    if not (low <= high):
        return 0, 0
    if kind == 0:
        inverse_span = _inverse_span(t0, t1)
        slope = np.float32(bins - 1)
        return (_trilinear_first_bin(_normalised_time(low, t0, inverse_span), slope, bins),
                _trilinear_first_bin(_normalised_time(high, t0, inverse_span), slope, bins) + 2)
    if kind == 1:
        inverse_span = _inverse_span(t0, t1)
        nodes_per_unit = (bins - 1) * resolution
        low_node, _ = _table_position(_normalised_time(low, t0, inverse_span), nodes_per_unit)
        high_node, _ = _table_position(_normalised_time(high, t0, inverse_span), nodes_per_unit)
        # both ends of a bin's range grow with the node, so the lowest node gives the first bin
        return (_table_bins(low_node, bins, resolution, support_low, support_high)[0],
                _table_bins(high_node, bins, resolution, support_low, support_high)[1])
    span = t1 - t0
    scaled_low = _voxel_scaled(low, t0, span, bins)
    scaled_high = min(_voxel_scaled(high, t0, span, bins), np.float64(bins - 1))
    return min(np.int64(scaled_low), bins - 1), min(np.int64(scaled_high) + 2, bins)


@nb.njit(cache=True, nogil=True)
def _merge_chunks(out, partials, reached, start, stop, keep_max):
    """Planes [start, stop) of ``out`` := the sum (or, with ``keep_max``, the maximum) over
    chunks of the planes each reached.

    Chunk 0 wrote into ``out``, chunk c > 0 into ``partials[c - 1]``; a plane no chunk
    reached is zero, one only a later chunk reached is copied rather than added.
    """
    for channel in range(start, stop):
        filled = reached[0, channel]
        for c in range(1, reached.shape[0]):
            if not reached[c, channel]:
                continue
            if filled and keep_max:
                np.maximum(out[channel], partials[c - 1, channel], out[channel])
            elif filled:
                out[channel] += partials[c - 1, channel]
            else:
                out[channel] = partials[c - 1, channel]
                filled = True
        if not filled:
            out[channel] = 0.0


def _as_field(values, name: str, length: int | None) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise EventValidationError(f"embed_fast: field '{name}' must be one-dimensional, got shape {arr.shape}")
    if arr.dtype.kind not in "iufb":
        raise EventValidationError(f"embed_fast: field '{name}' must be numeric, got dtype {arr.dtype}")
    if length is not None and len(arr) != length:
        raise EventValidationError(
            f"embed_fast: field '{name}' has {len(arr)} events but 'x' has {length}; pass equal-length arrays"
        )
    return arr


def _check_out(out, shape) -> np.ndarray:
    if out is None:
        return np.empty(shape, dtype=np.float32)
    if (not isinstance(out, np.ndarray) or out.shape != shape or out.dtype != np.float32
            or not out.flags.c_contiguous or not out.flags.writeable):
        got = (out.shape, out.dtype) if isinstance(out, np.ndarray) else type(out).__name__
        raise EventValidationError(
            f"embed_fast: out must be a writeable C-contiguous float32 array of shape {shape}, got {got}"
        )
    return out


class FastEmbedder:
    """A reusable fast embedding: ``kind`` is ``"est"``, ``"count1"``, ``"count2"``, ``"voxel"``,
    ``"surface2"`` or ``"decay2"``.

    ``bins`` is EST's bins per polarity or the voxel grid's bins; ``kernel`` is an
    EST kernel table (``None``: the exact trilinear kernel). Build one from a
    module with :meth:`from_module` so the tracker embeds with whatever kernel
    the trained model holds. Keeps its scratch buffers between calls.
    """

    KINDS = ("est", "count1", "count2", "voxel", "surface2", "decay2")

    def __init__(self, kind: str, bins: int = 9, kernel: KernelTable | None = None,
                 decay_us: float = DECAY_TAU_US):
        if kind not in self.KINDS:
            raise ConfigError(f"FastEmbedder: unknown kind {kind!r}; choose one of {list(self.KINDS)}")
        if kernel is not None and kind != "est":
            raise ConfigError(f"FastEmbedder: a kernel table applies to 'est' only, not {kind!r}")
        if kernel is not None and kernel.bins != bins:
            raise ConfigError(f"FastEmbedder: kernel table has {kernel.bins} bins but bins={bins}; pass matching bins")
        minimum = 2 if kind == "est" else 1
        if kind in ("est", "voxel") and (int(bins) != bins or bins < minimum):
            raise ConfigError(f"FastEmbedder: {kind} needs an integer bins >= {minimum}, got {bins!r}")
        if not decay_us > 0:
            raise ConfigError(f"FastEmbedder: decay_us must be positive, got {decay_us!r}")
        self.kind = kind
        self.bins = int(bins)
        self.decay_us = float(decay_us)
        self.kernel = kernel
        self.num_channels = {"est": 2 * self.bins, "count1": 1, "count2": 2, "voxel": self.bins, "surface2": 2,
                             "decay2": 2}[kind]
        self._scratch: np.ndarray | None = None
        if kernel is not None:
            nonzero = np.flatnonzero(kernel.values)
            self._support = (int(nonzero[0]), int(nonzero[-1])) if len(nonzero) else (1, -1)
            # one extra node so interpolation at u = 1 (frac = 0) may read table[j + 1]
            self._table = np.append(kernel.values, np.float32(0.0))

    @classmethod
    def from_name(cls, name: str, bins: int = 9, kernel: KernelTable | None = None) -> "FastEmbedder":
        """The fast path of ``make_representation(name, bins)``."""
        if name not in REPRESENTATIONS:
            raise ConfigError(f"unknown representation {name!r}; choose one of {list(REPRESENTATIONS)}")
        if name == "est":
            return cls("est", kernel.bins if kernel is not None else bins, kernel)
        if kernel is not None:
            raise ConfigError(f"a kernel table applies to 'est' only, not {name!r}")
        return cls("voxel", 2) if name == "voxel2" else cls(name)

    @classmethod
    def from_module(cls, module, resolution: int = 256) -> "FastEmbedder":
        """Match a representation module, tabulating an EST's current kernel at ``resolution``."""
        from siamevent.representations.est import EventSpikeTensor
        from siamevent.representations.images import (EventCountImage, PolarityCountImage, PolarityDecayImage,
                                                       PolarityTimeSurface)
        from siamevent.representations.voxel import VoxelGrid

        if isinstance(module, PolarityTimeSurface):
            return cls("surface2")
        if isinstance(module, PolarityDecayImage):
            return cls("decay2", decay_us=module.tau_us)
        if isinstance(module, EventSpikeTensor):
            return cls("est", module.bins, module.kernel_table(resolution))
        if isinstance(module, VoxelGrid):
            return cls("voxel", module.bins)
        if isinstance(module, PolarityCountImage):
            return cls("count2")
        if isinstance(module, EventCountImage):
            return cls("count1")
        raise ConfigError(f"FastEmbedder.from_module: no fast path for {type(module).__name__}")

    def __call__(self, x, y, t, p, height: int, width: int, t0=None, t1=None, out=None) -> np.ndarray:
        """Embed one event set into a ``(num_channels, height, width)`` float32 array."""
        from siamevent.representations.batch import check_grid

        height, width = check_grid(height, width)
        x = _as_field(x, "x", None)
        y, t, p = (_as_field(v, k, len(x)) for v, k in ((y, "y"), (t, "t"), (p, "p")))
        out = _check_out(out, (self.num_channels, height, width))
        n = len(x)
        # a second chunk may cost a zeroing and an adding pass over a whole output-sized partial
        per_chunk = max(MIN_EVENTS_PER_THREAD, self.num_channels * height * width // 2)
        bounds = _split(n, max(1, min(num_threads(), n // per_chunk)))
        # the chunks' time ranges give the default window and, with several chunks, the planes
        # each chunk can reach: time-sorted chunks share only the planes at their boundary
        ranges = []
        if n and (t0 is None or t1 is None or len(bounds) > 1):
            time_range = _integer_time_range if t.dtype.kind in "iu" else _time_range
            ranges = _run_chunks(time_range, bounds, lambda c, start, stop: (t, start, stop))
            t0 = min(r[0] for r in ranges) if t0 is None else t0
            t1 = max(r[1] for r in ranges) if t1 is None else t1
        t0 = 0.0 if t0 is None else float(t0)
        t1 = t0 if t1 is None else float(t1)
        if not (np.isfinite(t0) and np.isfinite(t1) and t1 >= t0):
            raise EventValidationError(f"embed_fast: the window must satisfy t0 <= t1, got t0={t0}, t1={t1}")
        if n == 0:
            out[:] = 0.0
            return out
        reached = self._reached_planes(ranges, len(bounds), t0, t1)
        # chunk 0 accumulates straight into ``out``; further chunks into private partials
        partials = self._partials_for((len(bounds) - 1, self.num_channels, height, width))
        buffers = [out, *partials]
        if self.kind == "est" and self.kernel is None:
            kernel, extra = _est_trilinear, (self.bins,)
        elif self.kind == "est":
            kernel = _est_table
            extra = (self.bins, self._table, self.kernel.resolution, *self._support)
        elif self.kind == "voxel":
            kernel, extra = _voxel, (self.bins,)
        elif self.kind == "surface2":
            kernel, extra = _surface, (SURFACE_DECAY,)
        elif self.kind == "decay2":
            kernel, extra = _decay, (self.decay_us,)
        else:
            kernel, extra = _count, (self.kind == "count2",)
        _run_chunks(kernel, bounds,
                    lambda c, start, stop: (x, y, t, p, start, stop, t0, t1, *extra, reached[c], buffers[c]))
        if len(partials):
            # a surface keeps each pixel's latest value: its chunks merge by maximum, not sum
            keep_max = self.kind == "surface2"
            _run_chunks(_merge_chunks, _split(self.num_channels, len(bounds)),
                        lambda c, start, stop: (out, partials, reached, start, stop, keep_max))
        return out

    def _reached_planes(self, ranges, num_chunks: int, t0: float, t1: float) -> np.ndarray:
        """``reached[c, channel]``: whether chunk c can write that plane, so must zero it first."""
        reached = np.ones((num_chunks, self.num_channels), dtype=np.bool_)
        if num_chunks == 1 or self.kind in ("count1", "count2", "surface2", "decay2"):
            return reached
        kind = 2 if self.kind == "voxel" else (0 if self.kernel is None else 1)
        resolution, support = (self.kernel.resolution, self._support) if self.kernel is not None else (1, (0, 0))
        for c, (low, high) in enumerate(ranges):
            if not (np.isfinite(low) and np.isfinite(high)):
                continue  # NaN times: keep every plane, the conservative choice
            first, stop = _reached_bins(kind, low, high, t0, t1, self.bins, resolution, *support)
            reached[c] = False
            for offset in range(0, self.num_channels, self.bins):
                reached[c, offset + first:offset + stop] = True
        return reached

    def _partials_for(self, shape) -> np.ndarray:
        if self._scratch is None or self._scratch.shape != shape:
            self._scratch = np.empty(shape, dtype=np.float32)
        return self._scratch


def embed_fast(name: str, x, y, t, p, height: int, width: int, t0=None, t1=None,
               kernel: KernelTable | None = None, out=None, *, bins: int = 9) -> np.ndarray:
    """The fast path of ``make_representation(name, bins)``: a ``(C, H, W)`` float32 array.

    ``kernel`` (EST only) is a :class:`KernelTable`, e.g. ``module.kernel_table()``;
    without one EST uses the exact trilinear kernel. ``out`` may be a
    preallocated output, which is overwritten and returned.
    """
    return FastEmbedder.from_name(name, bins, kernel)(x, y, t, p, height, width, t0, t1, out)


__all__ = ["FastEmbedder", "MIN_EVENTS_PER_THREAD", "embed_fast", "num_threads"]
