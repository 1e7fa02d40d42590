"""Procedural tracking scenes rendered at a high frame rate through the event simulator.

A scene is a textured background (a bundled scikit-image photo or procedural
noise, stripes, checker, blobs), a textured target shape, distractors behind it
(some look-alikes: the target's own sprite), optionally an occluder crossing in
front of it. Either the object moves over a fixed camera, the camera pans over a
static scene (the target moves with it), or both; the target may stop; a global
gain may ramp to under- or over-exposure. Frames are rendered at ``render_fps``
and fed to :class:`siamevent.simulator.EventSimulator`; GT rows are taken every
``render_fps / gt_rate_hz`` render frames. See docs/generator.md.

GT box convention: the axis-aligned box of the whole target (occluded parts
included, as trackers are scored); when partly out of view, the box of its
in-view mask; NaN when entirely out of view.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from siamevent.config import StrictConfig
from siamevent.errors import ConfigError
from siamevent.events.container import EventStream
from siamevent.simulator import SimulatorConfig

GENERATOR_SOURCE = "siamevent.scenes.generator"


@dataclass(frozen=True)
class SceneConfig(StrictConfig):
    """Knobs of the scene distribution; a ``(config, seed)`` pair fixes one scene exactly.

    Sizes are in pixels (``target_size_range``: the geometric mean of the target's
    width and height), speeds in pixels per second, probabilities per scene.
    ``render_fps`` must be a whole multiple of ``gt_rate_hz``. ``render_threads`` caps
    numba's and OpenCV's threads while rendering (0 keeps their defaults); one thread
    is fastest at these frame sizes (docs/generator.md), and data-loader workers
    parallelise across scenes instead.
    """

    width: int = 240
    height: int = 180
    duration_us: int = 1_000_000
    render_fps: float = 1000.0
    gt_rate_hz: float = 50.0
    target_size_range: tuple[float, float] = (24.0, 64.0)
    target_aspect_range: tuple[float, float] = (0.5, 2.0)
    target_scale_change: float = 0.25
    target_exit_fraction: float = 0.0
    speed_range_px_s: tuple[float, float] = (20.0, 160.0)
    camera_speed_range_px_s: tuple[float, float] = (20.0, 120.0)
    num_distractors_range: tuple[int, int] = (1, 4)
    lookalike_prob: float = 0.4
    camera_motion_prob: float = 0.4
    both_motion_prob: float = 0.5
    stop_prob: float = 0.4
    occlusion_prob: float = 0.3
    brightness_change_prob: float = 0.3
    under_exposure_gain_range: tuple[float, float] = (0.12, 0.4)
    over_exposure_gain_range: tuple[float, float] = (1.8, 3.5)
    photo_background_prob: float = 0.5
    simulator: SimulatorConfig = field(default_factory=SimulatorConfig)
    keep_frames: bool = True
    blur_ns: tuple[int, ...] = (8, 16)
    render_threads: int = 1

    def __post_init__(self) -> None:
        where = "SceneConfig"
        for name in ("width", "height", "duration_us"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{where}.{name}: must be > 0, got {getattr(self, name)!r}")
        if not (self.render_fps > 0 and self.gt_rate_hz > 0):
            raise ConfigError(f"{where}: render_fps and gt_rate_hz must be > 0, got "
                              f"{self.render_fps!r} and {self.gt_rate_hz!r}")
        ratio = self.render_fps / self.gt_rate_hz
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ConfigError(
                f"{where}.render_fps: {self.render_fps} is not a whole multiple of gt_rate_hz "
                f"{self.gt_rate_hz}; pick e.g. render_fps = {max(1, round(ratio)) * self.gt_rate_hz:g}"
            )
        for name in ("target_size_range", "target_aspect_range", "speed_range_px_s",
                     "camera_speed_range_px_s", "num_distractors_range",
                     "under_exposure_gain_range", "over_exposure_gain_range"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ConfigError(f"{where}.{name}: expected 0 <= low <= high, got {(lo, hi)!r}")
        if self.target_size_range[0] < 4 or self.target_aspect_range[0] <= 0:
            raise ConfigError(f"{where}.target_size_range / target_aspect_range: the target must be "
                              f">= 4 px with a positive aspect ratio")
        for name in ("lookalike_prob", "camera_motion_prob", "both_motion_prob", "stop_prob",
                     "occlusion_prob", "brightness_change_prob", "photo_background_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"{where}.{name}: a probability must lie in [0, 1], got {value!r}")
        if not 0.0 <= self.target_exit_fraction <= 0.9:
            raise ConfigError(f"{where}.target_exit_fraction: must lie in [0, 0.9], got "
                              f"{self.target_exit_fraction!r}")
        if self.target_scale_change < 0:
            raise ConfigError(f"{where}.target_scale_change: must be >= 0, got {self.target_scale_change!r}")
        if any(n < 1 for n in self.blur_ns):
            raise ConfigError(f"{where}.blur_ns: every N must be >= 1, got {self.blur_ns!r}")


@dataclass(eq=False)
class GeneratedScene:
    """One rendered scene: row ``i`` of every per-row field is at ``timestamps_us[i]``.

    Per-row fields: ``boxes``, ``masks``, ``visible_fraction``, ``frames``, ``blurred[n]``.
    ``masks`` (N, H, W) bool: pixels where the unoccluded target covers at least half a
    pixel. ``visible_fraction`` (N,): the share of the target not hidden by the occluder.
    ``first_frame``: the BGR frame at t = 0, kept even with ``keep_frames=False``.
    """

    events: EventStream
    boxes: np.ndarray
    timestamps_us: np.ndarray
    frames: list[np.ndarray] | None
    blurred: dict[int, list[np.ndarray]]
    masks: np.ndarray
    visible_fraction: np.ndarray
    first_frame: np.ndarray
    meta: dict
    config: SceneConfig
    seed: int

    @property
    def width(self) -> int:
        return self.events.width

    @property
    def height(self) -> int:
        return self.events.height

    def to_sequence(self, path: str | os.PathLike, overwrite: bool = False):
        """Write a sequence directory (events, GT, meta, frames/, blur_N/) and return its ``Sequence``."""
        import cv2

        from siamevent.data.sequence import (
            FRAME_TIMESTAMPS_FILE,
            FRAMES_DIR,
            Sequence,
            blur_dir_name,
            write_timestamps_us,
        )

        def write_images(folder: Path, images: list[np.ndarray]) -> None:
            folder.mkdir()
            for index, image in enumerate(images):
                if not cv2.imwrite(str(folder / f"{index:06d}.png"), image):
                    raise OSError(f"{folder / f'{index:06d}.png'}: cv2.imwrite failed")

        def write_extras(tmp_dir: Path) -> None:
            if self.frames is not None:
                write_images(tmp_dir / FRAMES_DIR, self.frames)
                write_timestamps_us(tmp_dir / FRAME_TIMESTAMPS_FILE, self.timestamps_us)
            for n, images in self.blurred.items():
                write_images(tmp_dir / blur_dir_name(n), images)

        return Sequence.create(path, self.events, self.boxes, self.timestamps_us, self.meta,
                               overwrite=overwrite, extra_writer=write_extras)


def generate_scene(config: SceneConfig, seed: int) -> GeneratedScene:
    """Render one scene; the same ``(config, seed)`` gives identical events, boxes and frames."""
    from siamevent.scenes.plan import plan_scene
    from siamevent.scenes.renderer import render_plan

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"generate_scene: seed must be a non-negative integer, got {seed!r}")
    plan = plan_scene(config, seed)
    simulator_seed = int(np.random.SeedSequence([plan.meta["simulator_seed"], config.simulator.seed])
                         .generate_state(1)[0] & 0x7FFFFFFF)
    rendered = render_plan(plan, config.simulator.replace(seed=simulator_seed), config.blur_ns,
                           config.keep_frames, config.render_threads)
    occluded = rendered.visible_fraction < 0.999
    attributes = plan.meta["attributes"] + ([] if rendered.in_view.all() else ["partially_out_of_view"])
    meta = {
        "source": GENERATOR_SOURCE,
        "seed": int(seed),
        "scene_config": config.to_dict(),
        "simulator": config.simulator.to_dict() | {"seed": simulator_seed},
        "render_fps": float(config.render_fps),
        "gt_rate_hz": float(config.gt_rate_hz),
        "blur_ns": list(config.blur_ns),
        "box_convention": "x,y,w,h 0-based; the whole target incl. occluded parts; partly out "
                          "of view: box of the in-view mask; NaN when out of view",
        **{k: v for k, v in plan.meta.items() if k != "simulator_seed"},
        "attributes": attributes,
        "occluded_gt_rows": np.flatnonzero(occluded).tolist(),
        "out_of_view_gt_rows": np.flatnonzero(~rendered.in_view).tolist(),
        "target_visible_fraction": np.round(rendered.visible_fraction, 4).tolist(),
    }
    return GeneratedScene(
        events=rendered.events,
        boxes=rendered.boxes,
        timestamps_us=rendered.timestamps_us,
        frames=rendered.frames,
        blurred=rendered.blurred,
        masks=rendered.masks,
        visible_fraction=rendered.visible_fraction,
        first_frame=rendered.first_frame,
        meta=meta,
        config=config,
        seed=int(seed),
    )


def scene_seeds(seed: int, num_sequences: int) -> list[int]:
    """Per-scene seeds of a dataset: scene ``i`` depends only on ``(seed, i)``."""
    return [int(np.random.SeedSequence([int(seed), i]).generate_state(1)[0]) for i in range(num_sequences)]


def generate_dataset(out_dir: str | os.PathLike, num_sequences: int, config: SceneConfig, seed: int,
                     progress: bool = True, overwrite: bool = False):
    """Write ``num_sequences`` scenes as ``scene_0000`` ... under ``out_dir`` and return the ``Dataset``.

    The config is saved beside them as ``scene_config.json`` with the dataset seed.
    """
    import json

    from tqdm import tqdm

    from siamevent.data.sequence import Dataset
    from siamevent.io_utils import atomic_write_text

    if num_sequences < 1:
        raise ConfigError(f"generate_dataset: num_sequences must be >= 1, got {num_sequences}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seeds = scene_seeds(seed, num_sequences)
    for index, scene_seed in enumerate(tqdm(seeds, desc="generate", unit="scene",
                                            disable=None if progress else True)):
        generate_scene(config, scene_seed).to_sequence(out_dir / f"scene_{index:04d}", overwrite=overwrite)
    atomic_write_text(out_dir / "scene_config.json",
                      json.dumps({"seed": int(seed), "num_sequences": int(num_sequences),
                                  "config": config.to_dict()}, indent=2) + "\n")
    return Dataset(out_dir)
