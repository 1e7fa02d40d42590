"""Textures for backgrounds and object fills: photos bundled with scikit-image and procedural patterns.

Every texture is a BGR ``float32`` image on a 0..255 scale. All randomness comes
from the ``numpy.random.Generator`` passed in, so a seed fixes the texture.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

# Images that ship inside the scikit-image wheel (skimage/data/*), so they load
# offline; the pooch-downloaded ones (e.g. motorcycle_left) are left out on purpose.
PHOTO_NAMES = (
    "astronaut",
    "camera",
    "coffee",
    "chelsea",
    "rocket",
    "brick",
    "grass",
    "gravel",
    "moon",
    "coins",
    "clock",
    "page",
    "text",
    "hubble_deep_field",
    "immunohistochemistry",
)
PROCEDURAL_KINDS = ("noise", "stripes", "checker", "blobs")
TEXTURE_KINDS = ("photo",) + PROCEDURAL_KINDS


@lru_cache(maxsize=None)
def load_photo(name: str) -> np.ndarray:
    """A bundled scikit-image photo as BGR float32 (cached; treat as read-only)."""
    import skimage.data

    image = np.asarray(getattr(skimage.data, name)())
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    bgr = np.ascontiguousarray(image[:, :, 2::-1]).astype(np.float32)
    bgr.setflags(write=False)
    return bgr


def value_noise(rng: np.random.Generator, height: int, width: int, octaves: int = 4,
                base_cells: int = 3, persistence: float = 0.55) -> np.ndarray:
    """Multi-octave value noise in [0, 1]: random lattices upsampled bicubically and summed."""
    total = np.zeros((height, width), np.float32)
    amplitude = 1.0
    for octave in range(octaves):
        cells = base_cells * 2**octave
        lattice = rng.random((cells + 1, cells + 1)).astype(np.float32)
        total += amplitude * cv2.resize(lattice, (width, height), interpolation=cv2.INTER_CUBIC)
        amplitude *= persistence
    return _normalise(total)


def stripes(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Oriented stripes in [0, 1], from soft sinusoids to hard bars."""
    u, _ = _rotated_grid(rng, height, width)
    period = rng.uniform(5.0, 28.0)
    wave = np.sin(2.0 * np.pi * u / period)
    sharpness = rng.uniform(1.0, 8.0)
    return _normalise(np.tanh(sharpness * wave))


def checker(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """A rotated checkerboard in {0, 1}."""
    u, v = _rotated_grid(rng, height, width)
    cell = rng.uniform(5.0, 24.0)
    return ((np.floor(u / cell) + np.floor(v / cell)) % 2).astype(np.float32)


def blobs(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Thresholded smooth noise: sharp-edged blobs, a texture with strong closed edges."""
    noise = value_noise(rng, height, width, octaves=2, base_cells=int(rng.integers(3, 7)))
    return (noise > np.median(noise)).astype(np.float32)


def colorize(rng: np.random.Generator, gray: np.ndarray) -> np.ndarray:
    """Map a [0, 1] pattern onto a dark and a bright random colour (luma gap >= 60)."""
    dark_luma = rng.uniform(15.0, 120.0)
    bright_luma = rng.uniform(dark_luma + 60.0, 245.0)
    dark = _tinted(rng, dark_luma)
    bright = _tinted(rng, bright_luma)
    out = dark[None, None, :] + gray[:, :, None] * (bright - dark)[None, None, :]
    return np.clip(out, 0.0, 255.0).astype(np.float32)


def photo_crop(rng: np.random.Generator, height: int, width: int, name: str | None = None) -> np.ndarray:
    """A random crop of a bundled photo, rescaled by a random zoom to ``height`` x ``width``."""
    photo = load_photo(name or str(rng.choice(PHOTO_NAMES)))
    ph, pw = photo.shape[:2]
    zoom = rng.uniform(0.6, 1.6)
    crop_h = int(min(ph, max(8, round(height / zoom))))
    crop_w = int(min(pw, max(8, round(width / zoom))))
    # Keep the aspect ratio of the request when the photo is too small for the zoom.
    scale = min(crop_h / height, crop_w / width)
    crop_h, crop_w = max(2, int(round(height * scale))), max(2, int(round(width * scale)))
    y0 = int(rng.integers(0, ph - crop_h + 1))
    x0 = int(rng.integers(0, pw - crop_w + 1))
    crop = photo[y0:y0 + crop_h, x0:x0 + crop_w]
    interpolation = cv2.INTER_AREA if crop_h > height else cv2.INTER_LINEAR
    return cv2.resize(crop, (width, height), interpolation=interpolation)


def random_texture(rng: np.random.Generator, height: int, width: int,
                   kinds: tuple[str, ...] = TEXTURE_KINDS) -> tuple[np.ndarray, str]:
    """A texture of a random kind; returns ``(bgr_float32, description)``."""
    kind = str(rng.choice(kinds))
    if kind == "photo":
        name = str(rng.choice(PHOTO_NAMES))
        return photo_crop(rng, height, width, name), f"photo:{name}"
    pattern = {"noise": value_noise, "stripes": stripes, "checker": checker, "blobs": blobs}[kind]
    return colorize(rng, pattern(rng, height, width)), kind


def _rotated_grid(rng: np.random.Generator, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    angle = rng.uniform(0.0, np.pi)
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    c, s = np.float32(np.cos(angle)), np.float32(np.sin(angle))
    return xs * c + ys * s, -xs * s + ys * c


def _tinted(rng: np.random.Generator, luma: float) -> np.ndarray:
    return np.clip(luma * (1.0 + rng.uniform(-0.45, 0.45, 3)), 0.0, 255.0).astype(np.float32)


def _normalise(values: np.ndarray) -> np.ndarray:
    lo, hi = float(values.min()), float(values.max())
    if hi - lo < 1e-6:
        return np.full(values.shape, 0.5, np.float32)
    return ((values - lo) / (hi - lo)).astype(np.float32)
