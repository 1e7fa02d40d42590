"""SiamFC on images: the frame-based baseline of the paper's Tables I and II.

The network is a ``SiamEventNet`` with ``representation="frames"`` (3-channel input),
trained by siamevent's own pipeline; the search step is the shared
:class:`~siamevent.tracking.siamese_core.SiameseLocator`, so SiamFC and SiamEvent
differ only in their input. Crops follow SiamEvent's rectangular target region
(``geometry.target_region_size``) resized to a square, rather than SiamFC's square
``sqrt((w+p)(h+p))`` region, and pixels outside the image are zero rather than the
mean colour: both as in the event tracker, so the comparison isolates the input.
Images enter the network as raw BGR values 0..255, channels first (siamfc-pytorch
feeds raw 0..255 values too).
"""

from __future__ import annotations

import os

import numpy as np

from siamevent.crops import crop_image
from siamevent.errors import TrackingError
from siamevent.geometry import check_box, region_floor_log, search_region_size, target_region_size
from siamevent.tracking.base import FrameTracker, TrackedBox
from siamevent.tracking.confidence import reported_box

SIAMFC_WEIGHTS_NAME = "siamfc"


def load_frames_model(weights: str | os.PathLike | None = None):
    """The frames network from ``weights`` or from the shipped ``weights/siamfc/model.pt``."""
    from siamevent.models.checkpoint import load_network
    from siamevent.tracking.pretrained import shipped_weights_path

    path = shipped_weights_path(SIAMFC_WEIGHTS_NAME) if weights is None else weights
    return load_network(path)[0]


def image_tensor(crop: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.moveaxis(crop, -1, 0), dtype=np.float32)


class SiamFCFrameTracker(FrameTracker):
    """SiamFC search on clean frames (``frames``) or N-merged blur (``blur_8``, ``blur_16``)."""

    def __init__(self, input_kind: str = "frames", weights: str | os.PathLike | None = None,
                 config: str = "paper", name: str | None = None, net=None, **overrides):
        from siamevent.tracking.config import tracker_preset
        from siamevent.tracking.siamese_core import SiameseLocator

        self.input_kind = input_kind
        self.name = name or ("siamfc" if input_kind == "frames" else f"siamfc-{input_kind.replace('_', '')}")
        net = load_frames_model(weights) if net is None else net
        model_config = getattr(net, "config", None)
        self.exemplar_size = int(getattr(model_config, "exemplar_size", 127))
        self.instance_size = int(getattr(model_config, "instance_size", 255))
        #: the region floor the weights were trained with (ModelConfig.min_region_frac)
        self.min_region_frac = float(getattr(model_config, "min_region_frac", 0.0))
        self.config = tracker_preset(config, **overrides)
        self.locator = SiameseLocator(net, self.config, self.exemplar_size, self.instance_size)
        self._state = None
        self._min_side = 0.0

    def init_frame(self, image: np.ndarray, box) -> None:
        x, y, w, h = check_box(box)
        cx, cy = x + w / 2, y + h / 2
        self._min_side = self.min_region_frac * max(image.shape[:2])
        rw, rh = target_region_size(w, h, self._min_side)
        self.locator.set_template(image_tensor(crop_image(image, cx, cy, rw, rh, self.exemplar_size)),
                                  region_floor_log(w, h, self._min_side))
        self._state = (cx, cy, w, h)

    def place(self, box) -> None:
        """Put the target at ``box``, keeping the template (one-step evaluation, ``experiments/one_step.py``)."""
        if self._state is None:
            raise TrackingError("place() before init_frame(): call init_frame(image, box) first")
        x, y, w, h = check_box(box)
        self._state = (x + w / 2, y + h / 2, w, h)

    def update_frame(self, image: np.ndarray) -> TrackedBox:
        cx, cy, w, h = self._state
        sw, sh = search_region_size(w, h, self.exemplar_size, self.instance_size, self._min_side)
        search = np.stack([
            image_tensor(crop_image(image, cx, cy, sw * s, sh * s, self.instance_size))
            for s in self.locator.scales
        ])
        height, width = image.shape[:2]
        location = self.locator.locate(search, (cx, cy), (w, h), (sw, sh), sensor_size=(width, height),
                                       search_floor_log=region_floor_log(w, h, self._min_side))
        (cx, cy), (w, h) = location.center, location.target_size
        self._state = (cx, cy, w, h)
        return reported_box((cx - w / 2, cy - h / 2, w, h), location.confidence, (width, height), self.config)
