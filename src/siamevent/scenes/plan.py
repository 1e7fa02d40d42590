"""Draw everything random about a scene up front: textures, sprites, paths, gain, metadata.

The plan holds, for every render frame, each layer's image-plane centre and
scale and the camera's view offset into the background canvas, so rendering is
a plain loop with no random draws (and a seed fixes the whole scene).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from siamevent.scenes.sprites import Sprite, make_sprite
from siamevent.scenes.textures import PROCEDURAL_KINDS, photo_crop, random_texture, value_noise
from siamevent.scenes.trajectories import (
    motion_clock,
    random_stops,
    scale_path,
    stop_envelope,
    wandering_path,
)

MOTION_OBJECT = "object"
MOTION_CAMERA = "camera"
MOTION_BOTH = "both"


@dataclass(eq=False)
class Layer:
    """One sprite and its image-plane path: ``centres`` (n, 2) of its support box, ``scales`` (n,)."""

    role: str
    sprite: Sprite
    centres: np.ndarray
    scales: np.ndarray

    def box(self, index: int) -> tuple[float, float, float, float]:
        """The support box ``x, y, w, h`` in the image at frame ``index`` (not clipped)."""
        width, height = self.sprite.support_size
        scale = float(self.scales[index])
        cx, cy = self.centres[index]
        return cx - scale * width / 2.0, cy - scale * height / 2.0, scale * width, scale * height

    def origin(self, index: int) -> tuple[float, float, float]:
        """``(left, top, scale)`` of the sprite array's corner at frame ``index``."""
        x0, y0, x1, y1 = self.sprite.support
        scale = float(self.scales[index])
        cx, cy = self.centres[index]
        return cx - scale * (x0 + x1) / 2.0, cy - scale * (y0 + y1) / 2.0, scale


@dataclass(eq=False)
class ScenePlan:
    """``times_us`` covers the warm-up frames (t < 0, for blur only) then t = 0 .. duration."""

    width: int
    height: int
    times_us: np.ndarray
    first_index: int
    gt_indices: np.ndarray
    canvas: np.ndarray
    camera: np.ndarray
    camera_moves: bool
    layers: list[Layer]
    target_index: int
    occluder_index: int | None
    gain: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def target(self) -> Layer:
        return self.layers[self.target_index]


def frame_times(config) -> tuple[np.ndarray, int, np.ndarray]:
    """Render times (µs, with warm-up before 0), index of t = 0, and the render indices of GT rows."""
    ratio = int(round(config.render_fps / config.gt_rate_hz))
    num_gt = int(np.floor(config.duration_us * 1e-6 * config.gt_rate_hz + 1e-9)) + 1
    last = (num_gt - 1) * ratio
    warmup = max(config.blur_ns, default=1) - 1
    indices = np.arange(-warmup, last + 1)
    times = np.round(indices * (1e6 / config.render_fps)).astype(np.int64)
    return times, warmup, warmup + np.arange(num_gt) * ratio


def plan_scene(config, seed: int) -> ScenePlan:
    """All random choices of one scene, from ``seed`` alone (plus ``config``)."""
    streams = np.random.SeedSequence(int(seed)).spawn(7)
    rng_background, rng_target, rng_motion, rng_distractors, rng_occluder, rng_gain, rng_sim = (
        np.random.default_rng(s) for s in streams
    )
    width, height = config.width, config.height
    times, first, gt_indices = frame_times(config)
    n = len(times)

    # --- what moves: the object, the camera, or both
    camera_moves = rng_motion.random() < config.camera_motion_prob
    motion = MOTION_OBJECT
    if camera_moves:
        motion = MOTION_BOTH if rng_motion.random() < config.both_motion_prob else MOTION_CAMERA
    stops = random_stops(rng_motion, config.duration_us) if rng_motion.random() < config.stop_prob else []

    # --- the target and its image-plane path (the camera follows from it in camera mode)
    envelope = stop_envelope(times, stops)
    target_sprite = _random_sprite(rng_target, config)
    target_scales = scale_path(rng_target, motion_clock(times, envelope), config.target_scale_change)
    support_w, support_h = target_sprite.support_size
    half_w = 0.5 * support_w * float(target_scales.max())
    half_h = 0.5 * support_h * float(target_scales.max())
    exit_x, exit_y = 2.0 * half_w * config.target_exit_fraction, 2.0 * half_h * config.target_exit_fraction
    target_bounds = (half_w - exit_x, half_h - exit_y, width - half_w + exit_x, height - half_h + exit_y)
    target_speed = rng_target.uniform(*config.speed_range_px_s)
    # Start fully in view whatever target_exit_fraction allows later: row 0 is the init box.
    target_start = (rng_target.uniform(half_w, max(half_w, width - half_w)),
                    rng_target.uniform(half_h, max(half_h, height - half_h)))
    target_path = wandering_path(rng_target, times, target_speed, target_bounds, envelope, target_start)

    # --- the camera: its view's top-left corner in canvas pixels, per frame
    if motion == MOTION_OBJECT:
        canvas_w, canvas_h = width, height
        camera = np.zeros((n, 2))
    elif motion == MOTION_CAMERA:
        # The target is fixed in the world, so the camera moves opposite to its image path.
        span = target_path.max(axis=0) - target_path.min(axis=0)
        canvas_w, canvas_h = width + int(np.ceil(span[0])) + 2, height + int(np.ceil(span[1])) + 2
        camera = target_path.max(axis=0)[None, :] - target_path
    else:
        canvas_w, canvas_h = 2 * width, 2 * height
        camera_speed = rng_motion.uniform(*config.camera_speed_range_px_s)
        camera = wandering_path(rng_motion, times, camera_speed,
                                (0.0, 0.0, float(canvas_w - width), float(canvas_h - height)))
    background, background_kind = _background(rng_background, config, canvas_h, canvas_w)

    # --- distractors behind the target, some of them look-alikes
    layers: list[Layer] = []
    distractor_meta = []
    num_distractors = int(rng_distractors.integers(config.num_distractors_range[0],
                                                   config.num_distractors_range[1] + 1))
    for _ in range(num_distractors):
        lookalike = rng_distractors.random() < config.lookalike_prob
        if lookalike:
            sprite = target_sprite.with_gain(rng_distractors.uniform(0.85, 1.15))
            scale = float(rng_distractors.uniform(0.85, 1.15))
        else:
            sprite = _random_sprite(rng_distractors, config)
            scale = 1.0
        # A moving camera films a static scene; otherwise distractors roam the canvas.
        speed = 0.0 if motion == MOTION_CAMERA else rng_distractors.uniform(*config.speed_range_px_s)
        world = wandering_path(rng_distractors, times, speed, (0.0, 0.0, float(canvas_w), float(canvas_h)))
        layers.append(Layer("lookalike" if lookalike else "distractor", sprite, world - camera,
                            np.full(n, scale)))
        distractor_meta.append({"lookalike": bool(lookalike), "shape": sprite.shape,
                                "texture": sprite.texture})

    target_index = len(layers)
    layers.append(Layer("target", target_sprite, target_path, target_scales))

    # --- an occluder that crosses in front of the target once
    occluder_index = None
    occlusion_meta = None
    if rng_occluder.random() < config.occlusion_prob:
        occluder, occlusion_meta = _occluder(rng_occluder, config, times, target_sprite, target_path)
        occluder_index = len(layers)
        layers.append(occluder)

    gain, brightness_meta = _gain_path(rng_gain, config, times)

    attributes = []
    if camera_moves:
        attributes.append("camera_motion")
    if stops:
        attributes.append("stop")
    if occluder_index is not None:
        attributes.append("occlusion")
    if brightness_meta is not None:
        attributes.append(f"{brightness_meta['kind']}_exposure")
    if any(d["lookalike"] for d in distractor_meta):
        attributes.append("lookalike")
    meta = {
        "motion": motion,
        "attributes": attributes,
        "background": background_kind,
        "target": {"shape": target_sprite.shape, "texture": target_sprite.texture,
                   "speed_px_s": round(float(target_speed), 3)},
        "distractors": distractor_meta,
        "stops_us": [list(s) for s in stops],
        "occlusion": occlusion_meta,
        "brightness": brightness_meta,
        "simulator_seed": int(rng_sim.integers(0, 2**31 - 1)),
    }
    return ScenePlan(width, height, times, first, gt_indices, background, camera, camera_moves,
                     layers, target_index, occluder_index, gain, meta)


def _random_sprite(rng: np.random.Generator, config) -> Sprite:
    """A target-sized textured shape: geometric-mean size in the range, aspect in its range."""
    size = rng.uniform(*config.target_size_range)
    aspect = np.exp(rng.uniform(np.log(config.target_aspect_range[0]), np.log(config.target_aspect_range[1])))
    width = min(size * np.sqrt(aspect), 0.6 * config.width)
    height = min(size / np.sqrt(aspect), 0.6 * config.height)
    return make_sprite(rng, width, height)


def _background(rng: np.random.Generator, config, height: int, width: int) -> tuple[np.ndarray, str]:
    if rng.random() < config.photo_background_prob:
        canvas = photo_crop(rng, height, width)
        kind = "photo"
    else:
        canvas, kind = random_texture(rng, height, width, PROCEDURAL_KINDS)
    # Soft shading over every background, so flat photo regions still carry some texture.
    shading = 0.75 + 0.5 * value_noise(rng, height, width, octaves=2, base_cells=2)
    return np.clip(canvas * shading[:, :, None], 0.0, 255.0).astype(np.float32), kind


def _occluder(rng: np.random.Generator, config, times: np.ndarray, target: Sprite,
              target_path: np.ndarray) -> tuple[Layer, dict]:
    target_w, target_h = target.support_size
    sprite = make_sprite(rng, target_w * rng.uniform(0.9, 1.6), target_h * rng.uniform(0.9, 1.6))
    duration_s = config.duration_us * 1e-6
    t_cross = rng.uniform(0.3, 0.7) * config.duration_us
    crossing_s = min(rng.uniform(0.15, 0.35), 0.5 * duration_s)
    occ_w, occ_h = sprite.support_size
    # Travel far enough that the occluder enters and leaves the target within the crossing time.
    distance = np.hypot(occ_w, occ_h) + np.hypot(target_w, target_h)
    speed = distance / crossing_s
    angle = rng.uniform(0.0, 2.0 * np.pi)
    at = int(np.argmin(np.abs(times - t_cross)))
    direction = np.array([np.cos(angle), np.sin(angle)])
    offsets = (times - times[at]).astype(np.float64)[:, None] * 1e-6 * speed * direction
    layer = Layer("occluder", sprite, target_path[at][None, :] + offsets, np.ones(len(times)))
    meta = {"t_cross_us": int(times[at]), "speed_px_s": round(float(speed), 3),
            "shape": sprite.shape, "texture": sprite.texture}
    return layer, meta


def _gain_path(rng: np.random.Generator, config, times: np.ndarray) -> tuple[np.ndarray, dict | None]:
    """A global gain ramp to under- or over-exposure (saturating at 255), possibly ramping back."""
    gain = np.ones(len(times))
    if not rng.random() < config.brightness_change_prob:
        return gain, None
    over = rng.random() < 0.5
    gain_range = config.over_exposure_gain_range if over else config.under_exposure_gain_range
    target_gain = rng.uniform(*gain_range)
    duration = config.duration_us
    ramp = rng.uniform(0.05, 0.2) * duration
    start = rng.uniform(0.15, 0.45) * duration
    back = rng.random() < 0.5
    end = start + ramp + rng.uniform(0.1, 0.3) * duration if back else None

    def smoothstep(t0: float) -> np.ndarray:
        u = np.clip((times - t0) / ramp, 0.0, 1.0)
        return 0.5 - 0.5 * np.cos(np.pi * u)

    level = smoothstep(start) - (smoothstep(end) if back else 0.0)
    gain = np.exp(np.log(target_gain) * level)
    meta = {"kind": "over" if over else "under", "gain": round(float(target_gain), 4),
            "ramp_up_us": [int(start), int(start + ramp)],
            "ramp_down_us": [int(end), int(end + ramp)] if back else None}
    return gain, meta
