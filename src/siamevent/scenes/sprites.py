"""Textured shapes (rectangles, ellipses, polygons) as premultiplied-alpha sprites.

A sprite carries a one-pixel transparent border so its anti-aliased edge
survives resampling, and its ``support``: the shape's sub-pixel extent in sprite
pixels, read from the coverage. The generator's GT box is that support mapped
into the image, which is why it agrees with the rendered mask.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numba
import numpy as np

from siamevent.scenes.textures import TEXTURE_KINDS, random_texture
from siamevent.errors import ConfigError

SHAPES = ("rectangle", "ellipse", "polygon")
SUPERSAMPLE = 4
PADDING = 1
_SUBPIXEL_BITS = 4


@dataclass(frozen=True, eq=False)
class Sprite:
    """``rgba``: (h, w, 4) float32, colour premultiplied by alpha; ``support``: (x0, y0, x1, y1).

    ``support`` is in sprite pixel units with pixel ``i`` spanning ``[i, i + 1)``.
    """

    rgba: np.ndarray
    support: tuple[float, float, float, float]
    shape: str
    texture: str

    @property
    def support_size(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.support
        return x1 - x0, y1 - y0

    def with_gain(self, gain: float) -> "Sprite":
        """The same shape with its colours scaled (look-alikes differ slightly in brightness)."""
        rgba = self.rgba.copy()
        rgba[:, :, :3] = np.minimum(rgba[:, :, :3] * gain, 255.0 * rgba[:, :, 3:])
        return Sprite(rgba, self.support, self.shape, self.texture)


def shape_coverage(rng: np.random.Generator, shape: str, width: int, height: int) -> np.ndarray:
    """Anti-aliased coverage in [0, 1] of a shape filling the ``width`` x ``height`` box."""
    ss = SUPERSAMPLE
    canvas = np.zeros((height * ss, width * ss), np.uint8)
    unit = 1 << _SUBPIXEL_BITS

    def fixed(u: np.ndarray) -> np.ndarray:
        # Continuous corner coordinates -> cv2's pixel-centre, fixed-point coordinates.
        return np.round((u * ss - 0.5) * unit).astype(np.int32)

    if shape == "rectangle":
        canvas[:] = 255
    elif shape == "ellipse":
        centre = tuple(int(v) for v in fixed(np.array([width / 2.0, height / 2.0])))
        axes = (int(round(width * ss / 2.0 * unit)), int(round(height * ss / 2.0 * unit)))
        cv2.ellipse(canvas, centre, axes, 0.0, 0.0, 360.0, 255, -1, cv2.LINE_8, _SUBPIXEL_BITS)
    elif shape == "polygon":
        vertices = _star_convex_polygon(rng)
        span = vertices.max(axis=0) - vertices.min(axis=0)
        vertices = (vertices - vertices.min(axis=0)) / span * np.array([width, height])
        cv2.fillPoly(canvas, [fixed(vertices)], 255, cv2.LINE_8, _SUBPIXEL_BITS)
    else:
        raise ConfigError(f"shape: unknown shape {shape!r}; expected one of {SHAPES}")
    return cv2.resize(canvas.astype(np.float32) / 255.0, (width, height), interpolation=cv2.INTER_AREA)


def make_sprite(rng: np.random.Generator, width: int, height: int, shape: str | None = None,
                texture_kinds: tuple[str, ...] = TEXTURE_KINDS) -> Sprite:
    """A random textured shape whose fill covers ``width`` x ``height`` pixels."""
    width, height = max(int(round(width)), 2), max(int(round(height)), 2)
    shape = shape or str(rng.choice(SHAPES))
    coverage = shape_coverage(rng, shape, width, height)
    fill, texture = random_texture(rng, height, width, texture_kinds)
    rgba = np.zeros((height + 2 * PADDING, width + 2 * PADDING, 4), np.float32)
    inner = rgba[PADDING:PADDING + height, PADDING:PADDING + width]
    inner[:, :, :3] = fill * coverage[:, :, None]
    inner[:, :, 3] = coverage
    return Sprite(rgba, _support(rgba[:, :, 3]), shape, texture)


def _support(alpha: np.ndarray) -> tuple[float, float, float, float]:
    """The shape's extent in sprite pixels, to sub-pixel precision.

    A straight edge that covers a fraction c of its outermost pixel column ends c into
    that column; so each side is the outermost covered column plus its peak coverage.
    A sharp tip covers little of its last column and so counts for little, as it does
    in the rendered mask.
    """
    def extent(peak: np.ndarray) -> tuple[float, float]:
        covered = np.flatnonzero(peak > 0.0)
        first, last = covered[0], covered[-1]
        return float(first + 1.0 - peak[first]), float(last + peak[last])

    x0, x1 = extent(alpha.max(axis=0))
    y0, y1 = extent(alpha.max(axis=1))
    return x0, y0, x1, y1


def _star_convex_polygon(rng: np.random.Generator) -> np.ndarray:
    """3-9 vertices at sorted angles with jittered radii; never spiky enough to lose its extremes."""
    count = int(rng.integers(3, 10))
    angles = np.sort(rng.uniform(0.0, 2.0 * np.pi, count))
    # Spread the angles so no two vertices collapse into a sliver.
    angles = 0.5 * angles + 0.5 * (angles[0] + np.arange(count) * 2.0 * np.pi / count)
    radii = rng.uniform(0.55, 1.0, count)
    return np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)


def composite(frame: np.ndarray, sprite: Sprite, left: float, top: float, scale: float):
    """Paint ``sprite`` over ``frame`` (H, W, 3 float32) in place, its array origin at ``(left, top)``.

    Returns what :func:`place` returned (the resampled ROI and its origin), or ``None``
    when the sprite lies entirely outside the frame.
    """
    placed = place(sprite, left, top, scale, frame.shape[1], frame.shape[0])
    if placed is None:
        return None
    warped, x0, y0 = placed
    _blend_premultiplied(frame, warped, x0, y0)
    return placed


@numba.njit(cache=True)
def _blend_premultiplied(frame, rgba, x0, y0):
    # One fused pass: the numpy version makes four temporaries per sprite per frame.
    height, width = rgba.shape[:2]
    for y in range(height):
        for x in range(width):
            alpha = rgba[y, x, 3]
            if alpha == 0.0:
                continue
            keep = 1.0 - alpha
            for c in range(3):
                frame[y0 + y, x0 + x, c] = frame[y0 + y, x0 + x, c] * keep + rgba[y, x, c]


def place(sprite: Sprite, left: float, top: float, scale: float, width: int, height: int):
    """Resample ``sprite`` at sub-pixel ``(left, top)`` and ``scale``, clipped to the image.

    Returns ``(rgba_roi, x0, y0)`` with the ROI's integer origin, or ``None`` when outside.
    """
    sh, sw = sprite.rgba.shape[:2]
    x0, y0 = max(math.floor(left), 0), max(math.floor(top), 0)
    x1 = min(math.ceil(left + scale * sw), width)
    y1 = min(math.ceil(top + scale * sh), height)
    if x1 <= x0 or y1 <= y0:
        return None
    # Pixel i of the sprite spans [i, i+1); cv2 maps pixel centres, hence the half-pixel terms.
    matrix = np.array(
        [[scale, 0.0, left + 0.5 * scale - 0.5 - x0], [0.0, scale, top + 0.5 * scale - 0.5 - y0]],
        np.float64,
    )
    warped = cv2.warpAffine(sprite.rgba, matrix, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    if warped.ndim == 2:
        warped = warped[:, :, None]
    return warped, x0, y0
