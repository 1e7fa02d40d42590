"""Experiment configs: the model, the training pairs and the optimiser, plus the presets.

An :class:`ExperimentConfig` holds one :class:`ModelConfig` and one
:class:`TrainConfig`. It is saved as ``config.json`` beside every checkpoint
and inside it, so a checkpoint always says which network it holds.

Presets (see ``docs/training.md`` for how they depart from the paper):

* ``paper``: AlexNet-BN on 18-channel EST crops of 127 / 255 px, 50 epochs,
  SGD (momentum 0.9, weight decay 5e-4), learning rate decayed exponentially
  from 1e-2 to 1e-5 (siamfc-pytorch; the paper only says "dynamic").
* ``fast``: the same pipeline with quarter-width channels (conv5: 64),
  111 / 223 px crops (15x15 response) and two-channel count images scaled by
  their mean (``input_norm="mean"``) in place of EST: chosen on the real-video
  ``val`` split (docs/results.md), cheap enough for >= 30 fps tracking on two
  CPU cores (docs/performance.md).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Literal

from siamevent.config import StrictConfig
from siamevent.errors import ConfigError
from siamevent.models.config import TOTAL_STRIDE, ModelConfig, Representation, feature_size
from siamevent.models.scale_head import MAX_LOG_CHANGE

__all__ = ["TOTAL_STRIDE", "ExperimentConfig", "ModelConfig", "PairConfig", "Representation", "SceneSettings",
           "TrainConfig", "feature_size", "load_experiment_config", "preset"]

#: the common and aspect size errors together (4/3 of this) stay inside what the scale head expresses
MAX_SIZE_JITTER = 0.75 * MAX_LOG_CHANGE

@dataclasses.dataclass(frozen=True)
class SceneSettings(StrictConfig):
    """Procedural scenes for on-the-fly training pairs (passed to ``SceneConfig``)."""

    width: int = 240
    height: int = 180
    duration_us: int = 400_000
    #: half the generator's default: rendering dominates a CPU training step
    render_fps: float = 500.0
    gt_rate_hz: float = 50.0
    #: consecutive pairs drawn from one generated scene (a batch of 8 then spans 2 scenes)
    pairs_per_scene: int = 4
    #: target side range (geometric mean of w and h, pixels), as ``SceneConfig.target_size_range``
    target_size_range: tuple[float, float] = (24.0, 64.0)
    #: share of scenes with a moving camera, as ``SceneConfig.camera_motion_prob``
    camera_motion_prob: float = 0.4
    #: share of scenes on a photo background, as ``SceneConfig.photo_background_prob``
    photo_background_prob: float = 0.5
    #: how many distractor objects a scene holds, as ``SceneConfig.num_distractors_range``
    num_distractors_range: tuple[int, int] = (1, 4)
    #: target and camera speeds (pixels per second), as ``SceneConfig.speed_range_px_s`` and
    #: ``SceneConfig.camera_speed_range_px_s``
    speed_range_px_s: tuple[float, float] = (20.0, 160.0)
    camera_speed_range_px_s: tuple[float, float] = (20.0, 120.0)

    def __post_init__(self) -> None:
        if self.pairs_per_scene < 1:
            raise ConfigError(f"SceneSettings.pairs_per_scene={self.pairs_per_scene} must be at least 1")


@dataclasses.dataclass(frozen=True)
class PairConfig(StrictConfig):
    """How one (template, search) training pair is drawn from a sequence."""

    #: template events are those in [t2 - template_window_us, t2]
    template_window_us: int = 20_000
    #: search events are those in [t4 - search_window_us, t4]
    search_window_us: int = 20_000
    #: when set, each pair draws its search window length log-uniformly from this range
    #: instead, so the network sees the event densities of slower or faster update rates
    search_window_range_us: tuple[int, int] | None = None
    #: search events are those the tracker's update at the search row sees: the GT interval
    #: (t_{k-1}, t_k] before it (33 ms at 30 fps, 100 ms at 10 fps), instead of a fixed window
    search_window_gt_interval: bool = False
    #: cap on the search region's events per pixel, applied as the tracker's
    #: ``TrackerConfig.max_search_density`` is (only the latest events are kept); 0 = no cap
    max_search_density: float = 0.0
    #: the tracker's ``TrackerConfig.search_reach_us``: with GT-interval windows and a density
    #: cap, a search crop whose interval holds fewer events than the cap takes earlier events
    #: too, back to t4 - search_reach_us, up to the cap; 0 = the interval only
    search_reach_us: int = 0
    #: the largest gap t4 - t2 between template and search
    max_gap_us: int = 100_000
    #: how far the search window may start before the template window ends (t3 >= t2 - this)
    max_overlap_us: int = 0
    #: random shift of each crop centre, in output pixels (siamfc-pytorch: RandomCrop of 8 px)
    max_shift_px: float = 4.0
    #: random stretch of each region side: factor in [1 - s, 1 + s] (siamfc-pytorch: 0.05)
    max_stretch: float = 0.05
    #: build the template from target edge initialisation of the frame at the template time
    edge_init: bool = True
    #: floor (pixels) under the edge initialisation's virtual-camera sweep of 0.01 (w + h);
    #: 0 is the paper's sweep. Match ``TrackerConfig.edge_init_min_shift_px`` at test time
    edge_init_min_shift_px: float = 0.0
    #: with ``edge_init``, the share of pairs whose template is instead the target region's events
    #: in the template window, as the tracker takes it from an event file or a live stream (no
    #: frame), so that one network serves both template sources; 0 = every template edge-initialised
    event_template_fraction: float = 0.0
    #: warp the search events to the window's end along the global motion that sharpens them
    #: most (:mod:`siamevent.motion`), after the density cap; match ``TrackerConfig.motion_compensation``
    motion_compensation: bool = False
    #: sequence-directory sources: simulate the edge initialisation of every valid GT row of a
    #: sequence when it is first read (about 5 ms a row), so that no training step pays for it
    #: later; the pairs are the same either way
    precompute_edge_init: bool = False
    #: skip pairs whose template or search region holds fewer events than this
    min_events: int = 10
    #: (augmentation) each search crop drops a fraction of its events drawn uniformly from
    #: [0, this): the densities of fainter targets and sparser scenes; 0 = off
    search_event_dropout: float = 0.0
    #: (augmentation) probability that a pair's two crops are mirrored left-right together
    flip_prob: float = 0.0
    #: (augmentation) probability that a pair's two crops are mirrored top-bottom together (the
    #: aerial videos have no up; drawn after the left-right flip, independently of it)
    vflip_prob: float = 0.0
    #: (augmentation) probability that a pair's events are those of the video played backwards:
    #: in each crop every event's polarity is inverted and its time mirrored within its window,
    #: the events a brightness change makes when it runs the other way
    time_reversal_prob: float = 0.0
    #: fraction of negative pairs: the search region, of the same size, centred where it does
    #: not hold the target (same window), with every response cell labelled background
    #: (DaSiamRPN's distractor-aware training); 0 = off
    negative_fraction: float = 0.0
    #: where a negative pair's search region lies: "background" (on the template's sequence,
    #: away from its target) or "other_target" (centred on the target of another sequence of
    #: the dataset, at a GT row of its own: an object the network must not take for this one,
    #: DaSiamRPN's semantic negatives; needs ``TrainConfig.source="dataset"``)
    negative_source: Literal["background", "other_target"] = "background"
    #: (scale head) cut each search region for a wrong target size, as a tracker whose size
    #: lags the target's does: the log of the common size error is drawn from
    #: U(-size_jitter, size_jitter) and an aspect error from a third of that, and the scale
    #: head learns to undo them (``TrainingPair.size_log_change``); 0 = off
    size_jitter: float = 0.0

    def __post_init__(self) -> None:
        for name in ("template_window_us", "search_window_us", "max_gap_us"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"PairConfig.{name}={getattr(self, name)} must be positive")
        if self.search_window_range_us is not None:
            low, high = self.search_window_range_us
            if not 0 < low <= high:
                raise ConfigError(
                    f"PairConfig.search_window_range_us={self.search_window_range_us} must be "
                    "(low, high) with 0 < low <= high"
                )
        if self.max_search_density < 0:
            raise ConfigError(f"PairConfig.max_search_density={self.max_search_density} must be >= 0")
        if self.search_reach_us < 0:
            raise ConfigError(f"PairConfig.search_reach_us={self.search_reach_us} must be >= 0")
        if self.search_reach_us and not (self.search_window_gt_interval and self.max_search_density > 0):
            raise ConfigError(
                "PairConfig.search_reach_us needs search_window_gt_interval=true and a density cap "
                "(max_search_density > 0), as the tracker's does"
            )
        if not self.edge_init_min_shift_px >= 0:
            raise ConfigError(f"PairConfig.edge_init_min_shift_px={self.edge_init_min_shift_px} must be >= 0")
        if not 0.0 <= self.event_template_fraction <= 1.0:
            raise ConfigError(f"PairConfig.event_template_fraction={self.event_template_fraction} must lie in [0, 1]")
        if not 0.0 <= self.search_event_dropout < 1.0:
            raise ConfigError(f"PairConfig.search_event_dropout={self.search_event_dropout} must lie in [0, 1)")
        for name in ("flip_prob", "vflip_prob", "time_reversal_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"PairConfig.{name}={getattr(self, name)} must lie in [0, 1]")
        if not 0.0 <= self.size_jitter <= MAX_SIZE_JITTER:
            raise ConfigError(f"PairConfig.size_jitter={self.size_jitter} must lie in [0, {MAX_SIZE_JITTER}]")
        if not 0.0 <= self.negative_fraction < 1.0:
            raise ConfigError(f"PairConfig.negative_fraction={self.negative_fraction} must lie in [0, 1)")
        if self.max_overlap_us < 0:
            raise ConfigError(f"PairConfig.max_overlap_us={self.max_overlap_us} must be >= 0")
        if not 0 <= self.max_stretch < 1:
            raise ConfigError(f"PairConfig.max_stretch={self.max_stretch} must lie in [0, 1)")


@dataclasses.dataclass(frozen=True)
class TrainConfig(StrictConfig):
    """Optimiser, schedule, data source and bookkeeping."""

    epochs: int = 50
    #: pairs per epoch (all processes together)
    epoch_size: int = 2000
    #: pairs per optimiser step per process
    batch_size: int = 8
    lr_initial: float = 1e-2
    lr_final: float = 1e-5
    momentum: float = 0.9
    weight_decay: float = 5e-4
    #: label radius R in response cells (paper: 3)
    label_radius: float = 3.0
    #: > 0: soft labels exp(-d^2 / (2 sigma^2)) at distance d cells from the centre, in place of
    #: the disc of ``label_radius``; the cells above 0.5 weigh as the positives
    label_sigma: float = 0.0
    seed: int = 0
    num_workers: int = 0
    #: "generator" renders procedural scenes on the fly; "dataset" reads sequence dirs (--data)
    source: Literal["generator", "dataset"] = "generator"
    data_dir: str | None = None
    #: with source="dataset": the share of pairs drawn from procedural scenes (``scene``)
    #: instead, e.g. to keep what the generator teaches while training on real video
    procedural_fraction: float = 0.0
    #: train only on this split of ``data_dir/splits.json`` (e.g. "train"); None = every sequence
    data_split: str | None = None
    #: validation: sequences tracked every ``val_every_steps`` steps with the tracker preset
    #: ``val_tracker``; their success score picks ``best.pt`` (CLI: --val DIR, --val-split).
    #: None uses the preset each network ships with: "fast" for SiamEvent (``siamevent track``),
    #: "paper" (3 scales) for the SiamFC frames baseline (``siamevent evaluate --trackers siamfc``)
    val_dir: str | None = None
    val_split: str | None = None
    val_every_steps: int = 200
    val_tracker: Literal["fast", "paper"] | None = None
    #: TrackerConfig overrides of the validation tracker, "KEY=VALUE" as ``--tracker-set`` takes
    #: them (e.g. "max_search_density=0" for a network trained without the density cap)
    val_tracker_set: tuple[str, ...] = ()
    #: "tre": validate with OTB's temporal robustness evaluation, a run from the start of each of
    #: ``val_segments`` parts of every sequence (``siamevent evaluate --protocol tre``), which
    #: varies less between near-equal networks than one run per sequence ("ope") does; "sre":
    #: its spatial one, twelve runs from perturbed init boxes
    val_protocol: Literal["ope", "tre", "sre"] = "ope"
    val_segments: int = 20
    #: also keep the weights of every validated step under ``val/`` in the run directory
    keep_val_checkpoints: bool = False
    #: start the backbone and head from this checkpoint even if its input differs (e.g. the
    #: SiamFC frames network for an event network): every tensor of matching shape is copied,
    #: and conv1 of another input width gets the checkpoint's filters averaged over its input channels
    init_backbone: str | None = None
    #: distillation (network grafting, Hu, Delbruck & Liu 2020): a frames network (e.g. the SiamFC
    #: baseline trained on the same videos) sees the frames' crops of each pair's two regions, and
    #: the event network's conv5 features are pulled toward its features, with weight
    #: ``distill_weight`` beside the logistic loss; the frames network itself is not trained
    distill_from: str | None = None
    distill_weight: float = 1.0
    #: what the student is pulled toward: the teacher's conv5 ``"features"``, or its
    #: ``"response"`` maps (soft targets: per cell, the KL divergence of the student's target
    #: probability from the teacher's, Hinton et al. 2015), which leave the features free
    distill_target: Literal["features", "response"] = "features"
    #: with ``distill_target="response"``: also pull the conv5 features toward the teacher's,
    #: with this weight (both terms at once; the log's ``distill_features``); 0 = responses only
    distill_feature_weight: float = 0.0
    #: start from the weights of this checkpoint (fine-tuning); its model config must match
    init_weights: str | None = None
    #: with a frames template (``model.template_input="frames"``) also train its backbone;
    #: by default it stays the frames network ``init_backbone`` gave it, BatchNorm included
    train_template_backbone: bool = False
    #: network modules whose weights stay as the start gave them (e.g. "backbone.conv3", or
    #: "backbone" for all of it): kept out of the optimiser, their BatchNorm statistics still
    #: follow the new input, so a frames network's deeper layers keep what they know
    frozen_layers: tuple[str, ...] = ()
    #: the frozen layers keep their BatchNorm statistics too (eval mode): what they compute stays
    #: exactly what the start computed, e.g. to train only a scale head on a finished network
    frozen_statistics: bool = False
    #: with ``model.scale_head``: weight of its loss (smooth L1 on the log size change, logged as "scale")
    scale_weight: float = 1.0
    scene: SceneSettings = dataclasses.field(default_factory=SceneSettings)
    pairs: PairConfig = dataclasses.field(default_factory=PairConfig)
    checkpoint_every_steps: int = 200
    #: torch threads per process on the CPU (0 leaves torch's default)
    num_threads: int = 0
    device: Literal["auto", "cpu", "cuda"] = "auto"
    #: on CUDA, mixed precision: float16 autocast for the forward pass, with loss scaling (CLI: --amp)
    amp: bool = False

    def __post_init__(self) -> None:
        for name in ("epochs", "epoch_size", "batch_size", "checkpoint_every_steps", "val_every_steps", "val_segments"):
            if getattr(self, name) < 1:
                raise ConfigError(f"TrainConfig.{name}={getattr(self, name)} must be at least 1")
        if not 0 < self.lr_final <= self.lr_initial:
            raise ConfigError(
                f"TrainConfig: need 0 < lr_final ({self.lr_final}) <= lr_initial ({self.lr_initial})"
            )
        if self.source == "dataset" and not self.data_dir:
            raise ConfigError("TrainConfig.source='dataset' needs data_dir (CLI: --data DIR)")
        if not 0.0 <= self.procedural_fraction <= 1.0:
            raise ConfigError(f"TrainConfig.procedural_fraction={self.procedural_fraction} must lie in [0, 1]")
        if self.pairs.negative_source == "other_target" and self.source != "dataset":
            raise ConfigError("TrainConfig.pairs.negative_source='other_target' takes negatives from other "
                              "sequences of a dataset; it needs source='dataset' (CLI: --data DIR)")
        if self.procedural_fraction and self.source != "dataset":
            raise ConfigError("TrainConfig.procedural_fraction mixes procedural pairs into a dataset; "
                              "it needs source='dataset' (CLI: --data DIR)")
        if self.frozen_statistics and not self.frozen_layers:
            raise ConfigError("TrainConfig.frozen_statistics keeps the statistics of frozen_layers; name them")
        if not self.scale_weight >= 0:
            raise ConfigError(f"TrainConfig.scale_weight={self.scale_weight} must be >= 0")
        if self.distill_weight < 0:
            raise ConfigError(f"TrainConfig.distill_weight={self.distill_weight} must be >= 0")
        if not self.distill_feature_weight >= 0:
            raise ConfigError(f"TrainConfig.distill_feature_weight={self.distill_feature_weight} must be >= 0")
        if self.distill_feature_weight and self.distill_target != "response":
            raise ConfigError("TrainConfig.distill_feature_weight adds the feature term to response "
                              "distillation; it needs distill_target='response'")
        if not self.label_sigma >= 0:
            raise ConfigError(f"TrainConfig.label_sigma={self.label_sigma} must be >= 0")
        if self.init_weights and self.init_backbone:
            raise ConfigError("TrainConfig: give init_weights or init_backbone, not both")

    def learning_rate(self, epoch: int) -> float:
        """siamfc-pytorch's exponential decay: lr_initial at epoch 0, lr_final at the last epoch."""
        if self.epochs == 1:
            return self.lr_initial
        gamma = (self.lr_final / self.lr_initial) ** (1.0 / (self.epochs - 1))
        return self.lr_initial * gamma ** epoch


@dataclasses.dataclass(frozen=True)
class ExperimentConfig(StrictConfig):
    """Everything one training run needs; saved beside (and inside) every checkpoint."""

    name: str = "paper"
    model: ModelConfig = dataclasses.field(default_factory=ModelConfig)
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)

    def with_overrides(self, assignments: list[str]) -> "ExperimentConfig":
        """Apply ``key.sub=value`` strings (values parsed as YAML: numbers, true/false, null)."""
        import yaml

        data = self.to_dict()
        for item in assignments:
            key, sep, raw = item.partition("=")
            if not sep or not key:
                raise ConfigError(f"--set {item!r}: expected key=value, e.g. train.batch_size=4")
            node = data
            parts = key.split(".")
            for part in parts[:-1]:
                if not isinstance(node.get(part), dict):
                    raise ConfigError(f"--set {item!r}: {part!r} is not a config section")
                node = node[part]
            if parts[-1] not in node:
                raise ConfigError(
                    f"--set {item!r}: unknown key {parts[-1]!r}; valid keys are {sorted(node)}"
                )
            node[parts[-1]] = yaml.safe_load(raw)
        return ExperimentConfig.from_dict(data)


def _paper() -> ExperimentConfig:
    return ExperimentConfig(name="paper")


def _fast() -> ExperimentConfig:
    return ExperimentConfig(
        name="fast",
        # SiamFC's 0.001 response scale suits 256 x 6 x 6 template features; a quarter-width
        # net with 111 px templates correlates 64 x 4 x 4, ~9x fewer terms, so the scale
        # grows by that factor to start from the same logit range (0.001 left it training
        # from near-zero responses: docs/training.md).
        # count2 with the "mean" input normalisation: the best embedding and normalisation on the
        # real-video val split at an equal budget (docs/results.md, "Table III"), and
        # 3.5x cheaper to train than EST on real windows (docs/training.md, "Training on real video").
        # The scale head of the shipped network, so that --init-weights of the shipped weights fits;
        # it learns from search regions cut for a wrong size (docs/results.md, "What was tried").
        model=ModelConfig(representation="count2", input_norm="mean", exemplar_size=111, instance_size=223,
                          width_mult=0.25, head_scale=0.01, scale_head=True),
        train=TrainConfig(epochs=20, epoch_size=1000, batch_size=8, lr_initial=1e-2, lr_final=1e-4,
                          pairs=PairConfig(size_jitter=0.25)),
    )


PRESETS = {"paper": _paper, "fast": _fast}


def preset(name: str) -> ExperimentConfig:
    """The named preset (``paper`` or ``fast``)."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)} or a .json/.yaml path") from None


def load_experiment_config(spec: str | os.PathLike) -> ExperimentConfig:
    """A preset name or the path of a saved JSON/YAML config."""
    if isinstance(spec, str) and spec in PRESETS:
        return preset(spec)
    path = Path(spec)
    if path.suffix.lower() not in (".json", ".yaml", ".yml"):
        raise ConfigError(f"--config {spec}: not a preset ({sorted(PRESETS)}) nor a .json/.yaml file")
    return ExperimentConfig.load(path)
