"""Crops: region grids, bilinear resampling, and crop-then-embed == embed-then-crop."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from siamevent.crops import (
    crop_image,
    crop_region_events,
    crop_tensor,
    embed_region,
    embed_regions_torch,
)
from siamevent.events import EventStream
from siamevent.representations import FastEmbedder, make_representation

WIDTH, HEIGHT = 64, 48


def random_stream(seed: int = 0, n: int = 4000) -> EventStream:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 10_000, n))
    return EventStream.from_arrays(
        rng.integers(0, WIDTH, n), rng.integers(0, HEIGHT, n), t, rng.integers(0, 2, n), WIDTH, HEIGHT
    )


def bilinear_reference(image: np.ndarray, cx, cy, rw, rh, out: int) -> np.ndarray:
    """Direct per-pixel bilinear sampling with zeros outside the image (slow, obvious)."""
    height, width = image.shape
    result = np.zeros((out, out))
    for i in range(out):
        for j in range(out):
            u = cx - rw / 2 + (j + 0.5) * rw / out - 0.5
            v = cy - rh / 2 + (i + 0.5) * rh / out - 0.5
            x0, y0 = int(np.floor(u)), int(np.floor(v))
            fx, fy = u - x0, v - y0
            for yy, wy in ((y0, 1 - fy), (y0 + 1, fy)):
                for xx, wx in ((x0, 1 - fx), (x0 + 1, fx)):
                    if 0 <= xx < width and 0 <= yy < height:
                        result[i, j] += wy * wx * image[yy, xx]
    return result


@pytest.mark.parametrize("region", [
    (32.0, 24.0, 20.0, 14.0),   # inside the sensor, upsampled
    (3.3, 45.7, 30.5, 22.2),    # crosses two sensor borders, sub-pixel centre
    (40.2, 10.9, 90.0, 70.0),   # larger than the sensor
])
def test_crop_image_matches_direct_bilinear_sampling(region):
    image = np.random.default_rng(1).random((HEIGHT, WIDTH))
    got = crop_image(image, *region, 31)
    np.testing.assert_allclose(got, bilinear_reference(image, *region, 31), atol=1e-5)


def test_crop_image_keeps_channels_and_zero_fills_outside():
    image = np.full((HEIGHT, WIDTH, 3), 100, np.uint8)
    crop = crop_image(image, -50.0, -50.0, 40.0, 40.0, 15)
    assert crop.shape == (15, 15, 3) and crop.dtype == np.float32
    assert not crop.any()
    inside = crop_image(image, 32.0, 24.0, 20.0, 20.0, 15)
    np.testing.assert_allclose(inside, 100.0, rtol=1e-6)


def test_identity_crop_returns_the_pixels():
    image = np.random.default_rng(2).random((HEIGHT, WIDTH)).astype(np.float32)
    crop = crop_image(image, 20.0 + 8, 10.0 + 8, 16.0, 16.0, 16)
    np.testing.assert_allclose(crop, image[10:26, 20:36], atol=1e-6)


def test_constant_image_stays_constant_under_any_inner_resampling():
    image = np.full((HEIGHT, WIDTH), 7.0, np.float32)
    for out in (15, 127, 255):
        np.testing.assert_allclose(crop_image(image, 31.3, 22.8, 30.0, 20.0, out), 7.0, rtol=1e-5)


def test_crop_region_events_selects_the_grid_and_time():
    stream = random_stream()
    region = crop_region_events(stream, 10.0, 40.0, 16.0, 20.0, 63, t0=2000, t1=5000)
    assert region.origin_x == 1 and region.origin_y == 29  # floor of first sample position
    assert region.origin_y + region.grid_height == HEIGHT  # clipped to the sensor
    sx, sy = region.x + region.origin_x, region.y + region.origin_y
    ev = stream.events
    expected = ((ev["t"] >= 2000) & (ev["t"] <= 5000) & (ev["x"] >= region.origin_x)
                & (ev["x"] < region.origin_x + region.grid_width) & (ev["y"] >= region.origin_y)
                & (ev["y"] < region.origin_y + region.grid_height))
    assert len(region) == int(expected.sum())
    np.testing.assert_array_equal(sx, ev["x"][expected])
    np.testing.assert_array_equal(sy, ev["y"][expected])


@pytest.mark.parametrize("name", ["count2", "est", "voxel2"])
@pytest.mark.parametrize("region", [(30.4, 20.6, 25.0, 18.0), (2.0, 3.0, 40.0, 40.0), (60.0, 47.0, 11.0, 9.0)])
def test_crop_events_then_embed_equals_embed_sensor_then_crop(name, region):
    stream = random_stream(3)
    embedder = FastEmbedder.from_name(name)
    t0, t1 = 1000, 9000
    cropped = embed_region(embedder, stream, *region, 47, t0, t1)
    window = stream.slice_time_right_closed(t0 - 1, t1)
    full = embedder(window.x, window.y, window.t, window.p, HEIGHT, WIDTH, t0, t1)
    np.testing.assert_allclose(cropped, crop_tensor(full, *region, 47), rtol=1e-5, atol=1e-5)


def test_region_outside_the_sensor_embeds_to_zeros():
    embedder = FastEmbedder.from_name("count2")
    crop = embed_region(embedder, random_stream(), -100.0, -100.0, 20.0, 20.0, 31, 0, 10_000)
    assert crop.shape == (2, 31, 31) and not crop.any()


def test_torch_path_equals_module_on_sensor_then_crop_and_is_differentiable():
    torch.manual_seed(0)
    module = make_representation("est", bins=3)
    stream = random_stream(4, 2000)
    regions_spec = [(30.4, 20.6, 25.0, 18.0), (5.0, 40.0, 12.0, 30.0)]
    windows = [(0, 10_000), (2000, 6000)]
    regions = [crop_region_events(stream, *r, 23, t0=w[0], t1=w[1]) for r, w in zip(regions_spec, windows)]
    crops = embed_regions_torch(module, regions, 23, windows)
    assert crops.shape == (2, 6, 23, 23)
    for k, ((cx, cy, rw, rh), (t0, t1)) in enumerate(zip(regions_spec, windows)):
        window = stream.slice_time_right_closed(t0 - 1, t1)
        table = torch.from_numpy(np.stack([window.x, window.y, window.t - t0, window.p], 1).astype(np.float32))
        full = module([table], HEIGHT, WIDTH, torch.tensor([[0.0, t1 - t0]])).detach().numpy()[0]
        np.testing.assert_allclose(crops[k].detach().numpy(), crop_tensor(full, cx, cy, rw, rh, 23),
                                   rtol=1e-4, atol=1e-5)
    crops.sum().backward()
    grads = [p.grad for p in module.parameters()]
    assert grads and all(g is not None for g in grads)
    assert any(float(g.abs().sum()) > 0 for g in grads)
