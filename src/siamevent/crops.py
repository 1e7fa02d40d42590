"""Target-centred crops of events, event tensors and images (pure functions).

Geometry. A region is a centre ``(cx, cy)`` and a size ``(rw, rh)`` in sensor
pixels (``siamevent.geometry.target_region_size`` for the template,
``search_region_size`` for the search). It is resampled to ``out x out`` crop
pixels. Pixel ``i`` covers ``[i, i + 1)``, so crop pixel ``j`` samples the sensor
at ``x = cx - rw/2 + (j + 0.5) * rw/out`` with bilinear weights between the
sensor pixel centres either side; sensor pixels outside the sensor count as zero
(the paper fills the part of a region beyond the sensor with zeros).

Resampling is ``torch.nn.functional.grid_sample`` (bilinear, zero padding) at
the same sample points in all three paths (NumPy inference, differentiable
training, images): it takes any number of channels at once and is exact, where
``cv2.warpAffine`` rounds its weights to 1/32 (measured max difference 0.02 on
values in [0, 1]) and needs one call per 4 channels; ``grid_sample`` took 1.1 ms
for 18 x 60 x 60 -> 255 x 255 on 2 threads (docs/training.md).

Events are cropped *before* embedding: the time window is found by binary
search, the region's events by a vectorised mask over that slice only, and the
embedding runs on the region's integer grid (clipped to the sensor). Cropping
events then embedding equals embedding the whole sensor then cropping the tensor
for any representation that is local per pixel (EST, counts, voxel grids).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from siamevent.events import EventStream

#: ``(x, y, t, p, height, width, t0, t1) -> (C, height, width) float32`` (``FastEmbedder``)
Embedder = Callable[..., np.ndarray]


@dataclass(frozen=True)
class RegionEvents:
    """The events of one region on its integer grid.

    ``x``, ``y`` are int64 grid coordinates (sensor coordinate minus ``origin``);
    the grid covers sensor pixels ``[origin_x, origin_x + grid_width)`` and the
    same in y, i.e. every pixel a bilinear sample of the region touches, clipped to
    the sensor. ``region`` is ``(cx, cy, rw, rh)`` in sensor pixels.
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray
    origin_x: int
    origin_y: int
    grid_width: int
    grid_height: int
    region: tuple[float, float, float, float]

    def __len__(self) -> int:
        return len(self.x)

    def as_tensor(self, t_origin: int = 0):
        """``(N, 4)`` float32 torch tensor of columns x, y, t - t_origin, p (the modules' input).

        Subtracting the window start first keeps microsecond resolution in float32.
        """
        import torch

        table = np.empty((len(self.x), 4), dtype=np.float32)
        table[:, 0], table[:, 1], table[:, 3] = self.x, self.y, self.p
        table[:, 2] = self.t - int(t_origin)
        return torch.from_numpy(table)


def _grid_span(lo: float, size: float, out_size: int, limit: int) -> tuple[int, int]:
    """First pixel and count of sensor pixels that bilinear samples of ``[lo, lo+size)`` touch."""
    step = size / out_size
    first = math.floor(lo + 0.5 * step - 0.5)
    last = math.floor(lo + (out_size - 0.5) * step - 0.5) + 1
    first, last = max(first, 0), min(last, limit - 1)
    return first, max(last - first + 1, 0)


def region_grid(cx: float, cy: float, rw: float, rh: float, out_size: int,
                width: int, height: int) -> tuple[int, int, int, int]:
    """``(origin_x, origin_y, grid_width, grid_height)`` of a region on a ``width x height`` sensor."""
    ox, gw = _grid_span(cx - rw / 2.0, rw, out_size, width)
    oy, gh = _grid_span(cy - rh / 2.0, rh, out_size, height)
    return ox, oy, gw, gh


def sample_positions(lo: float, size: float, out_size: int, origin: int) -> np.ndarray:
    """Crop-pixel sample positions along one axis, in grid pixel-centre coordinates (pixel k's centre is k)."""
    step = size / out_size
    return lo - origin + (np.arange(out_size) + 0.5) * step - 0.5


def sampling_grid(region: tuple[float, float, float, float], out_size: int, origin_x: int, origin_y: int,
                  grid_width: int, grid_height: int) -> np.ndarray:
    """``(out, out, 2)`` float32 (x, y) sample points for ``grid_sample(align_corners=False)``.

    Points beyond the grid read zeros (``padding_mode="zeros"``); the grid is
    clipped to the sensor, so that is the paper's zero fill outside the sensor.
    """
    cx, cy, rw, rh = region
    u = sample_positions(cx - rw / 2.0, rw, out_size, origin_x)
    v = sample_positions(cy - rh / 2.0, rh, out_size, origin_y)
    points = np.empty((out_size, out_size, 2), dtype=np.float32)
    points[..., 0] = (2.0 * (u[None, :] + 0.5) / grid_width - 1.0)
    points[..., 1] = (2.0 * (v[:, None] + 0.5) / grid_height - 1.0)
    return points


def resample(grids, points):
    """Bilinear ``(N, C, gh, gw)`` tensors at ``(N, out, out, 2)`` points -> ``(N, C, out, out)``."""
    import torch.nn.functional as F

    return F.grid_sample(grids, points, mode="bilinear", padding_mode="zeros", align_corners=False)


def _resample_numpy(grid: np.ndarray, region, out_size: int, origin_x: int, origin_y: int) -> np.ndarray:
    import torch

    grid = np.ascontiguousarray(grid, dtype=np.float32)
    _, grid_height, grid_width = grid.shape
    points = sampling_grid(region, out_size, origin_x, origin_y, grid_width, grid_height)
    with torch.no_grad():
        out = resample(torch.from_numpy(grid)[None], torch.from_numpy(points)[None])
    return out[0].numpy()


def _time_slice(stream: EventStream, t0: int | None, t1: int | None) -> np.ndarray:
    events = stream.events
    if t0 is None and t1 is None:
        return events
    i0 = 0 if t0 is None else stream.search_time(t0, "left")
    i1 = len(events) if t1 is None else stream.search_time(t1, "right")
    return events[i0:i1]


def crop_region_events(stream: EventStream, cx: float, cy: float, rw: float, rh: float,
                       out_size: int = 255, *, t0: int | None = None,
                       t1: int | None = None) -> RegionEvents:
    """The events of region ``(cx, cy, rw, rh)`` on its grid, optionally only ``t0 <= t <= t1``.

    ``out_size`` sets the bilinear footprint (the grid includes the pixels either
    side of the outermost sample). Work is proportional to the time slice.
    """
    if rw <= 0 or rh <= 0 or not all(math.isfinite(v) for v in (cx, cy, rw, rh)):
        raise ValueError(f"region must have a finite centre and positive size, got {(cx, cy, rw, rh)}")
    ox, oy, gw, gh = region_grid(cx, cy, rw, rh, out_size, stream.width, stream.height)
    events = _time_slice(stream, t0, t1)
    x = events["x"].astype(np.int64) - ox
    y = events["y"].astype(np.int64) - oy
    keep = (x >= 0) & (x < gw) & (y >= 0) & (y < gh)
    return RegionEvents(
        x=x[keep], y=y[keep], t=events["t"][keep], p=events["p"][keep],
        origin_x=ox, origin_y=oy, grid_width=gw, grid_height=gh,
        region=(float(cx), float(cy), float(rw), float(rh)),
    )


def embed_region(embedder: Embedder, stream: EventStream, cx: float, cy: float, rw: float, rh: float,
                 out_size: int, t0: int, t1: int, *, num_channels: int | None = None) -> np.ndarray:
    """Fast inference path: crop events, embed them on the region grid, resample to ``out_size``.

    Uses the events with ``t0 <= t <= t1`` (pass a stream already sliced to the
    tracker's ``(t_prev, t_now]`` window to get exactly that window) and normalises
    time by ``(t0, t1)``. Returns ``(C, out_size, out_size)`` float32; a region
    wholly outside the sensor gives zeros, which needs ``num_channels`` (or the
    embedder's ``num_channels`` attribute).
    """
    region = crop_region_events(stream, cx, cy, rw, rh, out_size, t0=t0, t1=t1)
    channels = num_channels if num_channels is not None else getattr(embedder, "num_channels", None)
    if region.grid_width == 0 or region.grid_height == 0:
        if channels is None:
            raise ValueError("region lies outside the sensor: pass num_channels to size the zero crop")
        return np.zeros((channels, out_size, out_size), dtype=np.float32)
    grid = embedder(region.x, region.y, region.t, region.p, region.grid_height, region.grid_width, t0, t1)
    return _resample_numpy(grid, region.region, out_size, region.origin_x, region.origin_y)


def embed_regions_torch(representation, regions: Sequence[RegionEvents], out_size: int,
                        windows: Sequence[tuple[int, int]]):
    """Differentiable batch path: ``(N, C, out_size, out_size)`` from N regions.

    Every region is embedded by ``representation`` (a torch module, see
    ``siamevent.representations``) on one shared grid as large as the largest
    region grid (a region's events never fall beyond its own grid, so the rest is
    zero, as outside the sensor), then resampled at its own sample points. Times
    are shifted to each window's start first so float32 keeps microseconds.
    """
    import torch

    if len(regions) != len(windows):
        raise ValueError(f"{len(regions)} regions but {len(windows)} windows")
    height = max(max(r.grid_height for r in regions), 1)
    width = max(max(r.grid_width for r in regions), 1)
    tensors = [*representation.parameters(), *representation.buffers()]
    device = tensors[0].device if tensors else torch.device("cpu")
    tables = [region.as_tensor(t_origin=t0).to(device) for region, (t0, _) in zip(regions, windows)]
    points = np.stack([sampling_grid(r.region, out_size, r.origin_x, r.origin_y, width, height) for r in regions])
    window_tensor = torch.tensor([[0.0, float(int(t1) - int(t0))] for t0, t1 in windows],
                                 dtype=torch.float32, device=device)
    grids = representation(tables, height, width, window_tensor)
    return resample(grids, torch.from_numpy(points).to(grids.device))


def crop_tensor(tensor: np.ndarray, cx: float, cy: float, rw: float, rh: float, out_size: int) -> np.ndarray:
    """Crop a full-sensor ``(C, H, W)`` tensor with the same sampling as :func:`embed_region`."""
    channels, height, width = tensor.shape
    ox, oy, gw, gh = region_grid(cx, cy, rw, rh, out_size, width, height)
    if gw == 0 or gh == 0:
        return np.zeros((channels, out_size, out_size), dtype=np.float32)
    return _resample_numpy(tensor[:, oy:oy + gh, ox:ox + gw], (cx, cy, rw, rh), out_size, ox, oy)


def crop_image(image: np.ndarray, cx: float, cy: float, rw: float, rh: float, out_size: int) -> np.ndarray:
    """Crop an ``(H, W)`` or ``(H, W, C)`` image to ``(out, out[, C])`` float32, zeros outside it."""
    image = np.asarray(image)
    planar = image[None] if image.ndim == 2 else np.moveaxis(image, -1, 0)
    crop = crop_tensor(planar.astype(np.float32, copy=False), cx, cy, rw, rh, out_size)
    return crop[0] if image.ndim == 2 else np.ascontiguousarray(np.moveaxis(crop, 0, -1))
