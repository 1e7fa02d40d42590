"""The network's own config: representation, crop sizes, backbone width, heads, input normalisation.

It lives beside the model (``siamevent.training.config`` re-exports it) so that the
model layer imports nothing from the training layer above it.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from siamevent.config import StrictConfig
from siamevent.errors import ConfigError

Representation = Literal["est", "count1", "count2", "voxel2", "surface2", "decay2", "frames"]
#: how event crops are scaled before the backbone (frames are never rescaled):
#: "none" feeds the embedding as it is; "log" feeds log(1 + |v|) with v's sign, which
#: compresses the dense windows of camera motion; "mean" divides each crop by the mean
#: absolute value of its non-zero pixels, so a crop's scale no longer depends on how
#: many events its window held
InputNorm = Literal["none", "log", "mean"]
#: what the template branch sees: "events" (the paper: the template's events or its edge
#: initialisation, through the shared backbone), or "frames": the first frame's crop through
#: a frames backbone of its own (``SiamEventNet.template_backbone``), a SiamFC frames network's,
#: so the search events are matched against what that network knows of the target
TemplateInput = Literal["events", "frames"]

#: AlexNet's total stride: one response cell is 8 crop pixels.
TOTAL_STRIDE = 8


def feature_size(crop_size: int) -> int:
    """Side of the conv5 feature map of a ``crop_size`` input (valid convolutions, no padding)."""
    size = (crop_size - 11) // 2 + 1  # conv1 11/2
    size = (size - 3) // 2 + 1  # pool 3/2
    size = size - 4  # conv2 5x5
    size = (size - 3) // 2 + 1  # pool 3/2
    return size - 6  # conv3, conv4, conv5: 3x3 each


def _check_crop_sizes(exemplar: int, instance: int) -> None:
    for name, size in (("exemplar_size", exemplar), ("instance_size", instance)):
        if size % TOTAL_STRIDE != 7 or feature_size(size) < 1:
            raise ConfigError(
                f"ModelConfig.{name}={size}: crop sizes must be 8k+7 with k >= 10 "
                "(e.g. 87, 111, 127, 223, 255) so that every layer divides evenly"
            )
    if instance <= exemplar:
        raise ConfigError(
            f"ModelConfig.instance_size={instance} must exceed exemplar_size={exemplar}"
        )


@dataclasses.dataclass(frozen=True)
class ModelConfig(StrictConfig):
    """The network: representation, crop sizes, backbone width and head."""

    representation: Representation = "est"
    #: time bins B of the representation (EST gives 2B channels)
    bins: int = 9
    exemplar_size: int = 127
    instance_size: int = 255
    #: multiplies every backbone channel count (1.0 = SiamFC's AlexNet)
    width_mult: float = 1.0
    #: initial value of the response scale (SiamFC's 0.001)
    head_scale: float = 0.001
    #: learn the response scale and bias (SiamFC's original "adjust" layer) or keep them fixed
    head_learnable: bool = True
    input_norm: InputNorm = "none"
    template_input: TemplateInput = "events"
    #: time constant (us) of the ``decay2`` leaky integration; its windows should span a few
    decay_us: float = 100_000.0
    #: a scale head (:mod:`siamevent.models.scale_head`) that regresses the target's size
    #: change from the depthwise correlation; ``TrackerConfig.scale_head_lr`` uses it
    scale_head: bool = False
    #: smallest side (geometric mean) of the target region, and so of the template and search
    #: regions, as a fraction of the sensor's longer side, in training pairs and in tracking
    #: alike; 0 keeps the paper's (w + p) x (h + p) for every target. A tiny target (8 x 16 px on
    #: a 320 px sensor) has a search region of 40 x 55 px that one fast update can leave
    min_region_frac: float = 0.0

    def __post_init__(self) -> None:
        _check_crop_sizes(self.exemplar_size, self.instance_size)
        if self.bins < 1:
            raise ConfigError(f"ModelConfig.bins={self.bins} must be at least 1")
        if not 0.0 < self.width_mult <= 4.0:
            raise ConfigError(f"ModelConfig.width_mult={self.width_mult} must lie in (0, 4]")
        if self.input_norm != "none" and self.representation == "frames":
            raise ConfigError("ModelConfig.input_norm applies to event crops; use 'none' with representation='frames'")
        if self.template_input == "frames" and self.representation == "frames":
            raise ConfigError("ModelConfig.template_input='frames' is for event networks; a frames network's "
                              "template is a frame already")
        if not self.decay_us > 0:
            raise ConfigError(f"ModelConfig.decay_us={self.decay_us} must be positive")
        if not 0.0 <= self.min_region_frac <= 1.0:
            raise ConfigError(f"ModelConfig.min_region_frac={self.min_region_frac} must lie in [0, 1]")
        if self.head_scale <= 0:
            raise ConfigError(f"ModelConfig.head_scale={self.head_scale} must be positive")

    @property
    def response_size(self) -> int:
        """Side of the response map (17 for 127 / 255)."""
        return feature_size(self.instance_size) - feature_size(self.exemplar_size) + 1

    @property
    def total_stride(self) -> int:
        return TOTAL_STRIDE
