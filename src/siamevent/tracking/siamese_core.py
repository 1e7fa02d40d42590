"""The SiamFC-style search step shared by SiamEvent and the SiamFC-on-frames baseline.

The core knows nothing about events or images: it takes the template tensor once
and, per update, one search tensor per scale, already cropped and resized by the
caller (events embedded by :mod:`siamevent.crops`, or image crops). It then

1. runs the network branches (torch or onnxruntime) to get one response map per scale,
2. upsamples each map bicubically (x16: 17 -> 272),
3. multiplies the non-unit scales by the scale penalty and keeps the scale whose
   map peaks highest,
4. with an online correlation filter (``online_filter_weight``, :mod:`.online_filter`), mixes
   its response to the winning scale's search features into that map, then normalises the map
   and mixes in the cosine window (``window_influence``),
5. maps the peak's displacement from the map centre back to sensor pixels,
6. moves the target size toward the winning scale by ``scale_lr``, and with a scale head
   (``scale_head_lr``) by the head's log size change read at the peak,
7. clamps centre and size to the sensor, and with the filter, teaches it this update's features
   with the target where step 5 found it.

This follows siamfc-pytorch's ``TrackerSiamFC.update`` step for step, except that
the search region may be rectangular (SiamEvent resizes the (h/2 + 3w/2) x
(w/2 + 3h/2) region to a square), so displacements are mapped per axis.

Branches: any object with ``template(z) -> state`` and ``responses(state, x) ->
(S, R, R) float32 ndarray`` works; a torch network exposing ``features`` and
``correlate`` (``siamevent.models.SiamEventNet``, whose ``template_features`` embeds the
template) is wrapped in
:class:`TorchBranches` automatically, and
:class:`siamevent.tracking.onnx_backend.OnnxBranches` runs exported graphs.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from siamevent.errors import TrackingError
from siamevent.geometry import cosine_window, scale_factors
from siamevent.tracking.confidence import located_confidence
from siamevent.tracking.config import TrackerConfig
from siamevent.tracking.online_filter import OnlineCorrelationFilter

#: located updates the online filter learns from before its response is used
ONLINE_FILTER_WARMUP = 3


class TorchBranches:
    """Run a ``features`` / ``correlate`` network in eval mode without autograd, on the device
    its parameters are on (crops go there, response maps come back as numpy)."""

    def __init__(self, net):
        import torch

        self._torch = torch
        self.net = net.eval()
        self.has_scale_head = getattr(net, "scale_head", None) is not None
        first = next(iter(net.parameters()), None) if hasattr(net, "parameters") else None
        self.device = first.device if first is not None else torch.device("cpu")

    def _tensor(self, array: np.ndarray):
        return self._torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32)).to(self.device)

    def template(self, z: np.ndarray):
        with self._torch.inference_mode():
            return self.net.template_features(self._tensor(z))

    def responses(self, template_features, x: np.ndarray) -> np.ndarray:
        return self._run(template_features, x, with_scales=False)[0]

    def responses_and_scales(self, template_features, x: np.ndarray):
        """``(S, R, R)`` responses and the scale head's ``(S, 2, R, R)`` maps (None without a head)."""
        return self._run(template_features, x, with_scales=self.has_scale_head)

    def responses_scales_and_features(self, template_features, x: np.ndarray, with_scales: bool):
        """As :meth:`responses_and_scales`, and the ``(S, C, F, F)`` search features."""
        return self._run(template_features, x, with_scales=with_scales and self.has_scale_head, with_features=True)

    def _run(self, template_features, x: np.ndarray, with_scales: bool, with_features: bool = False):
        torch = self._torch
        with torch.inference_mode():
            xf = self.net.features(self._tensor(x))
            # A template batch of 1 is shared by every scale (siamevent.models.head).
            out = self.net.correlate(template_features, xf)
            scales = self.net.scale_maps(template_features, xf).cpu().numpy() if with_scales else None
        if with_features:
            return out[:, 0].cpu().numpy(), scales, xf.cpu().numpy()
        return out[:, 0].cpu().numpy(), scales


def as_branches(net):
    """``net`` itself if it already speaks the branches protocol, else a :class:`TorchBranches`."""
    if hasattr(net, "template") and hasattr(net, "responses"):
        return net
    if hasattr(net, "features") and hasattr(net, "correlate"):
        return TorchBranches(net)
    raise TrackingError(
        f"{type(net).__name__} is not a Siamese network: it needs features()/correlate() "
        "(a torch SiamEventNet) or template()/responses() (an OnnxBranches)"
    )


@dataclass(frozen=True)
class Location:
    """The outcome of one search step."""

    center: tuple[float, float]
    target_size: tuple[float, float]
    #: the highest raw (upsampled, unnormalised) response of the winning scale
    peak_score: float
    scale_index: int
    #: how sure the search is of this peak, in [0, 1] (:func:`siamevent.tracking.confidence.located_confidence`
    #: of ``TrackerConfig.confidence_measure``)
    confidence: float = float("nan")


class SiameseLocator:
    """Template once, then :meth:`locate` per update.

    ``exemplar_size`` and ``instance_size`` are the square input sides of the
    template and search tensors (127 and 255 in the paper). The network stride is
    inferred from the response size as (instance - exemplar) / (R - 1), which holds
    for any fully convolutional, unpadded backbone such as SiamFC's AlexNet.
    """

    def __init__(self, net, config: TrackerConfig, exemplar_size: int, instance_size: int):
        if instance_size <= exemplar_size:
            raise TrackingError(
                f"instance_size ({instance_size}) must exceed exemplar_size ({exemplar_size}): "
                "the search region has to be larger than the template"
            )
        self.branches = as_branches(net)
        self.config = config
        self.exemplar_size = int(exemplar_size)
        self.instance_size = int(instance_size)
        self.scales = scale_factors(config.num_scales, config.scale_step)
        self.uses_scale_head = config.scale_head_lr > 0 and bool(getattr(self.branches, "has_scale_head", False))
        if config.online_filter_weight > 0 and not hasattr(self.branches, "responses_scales_and_features"):
            raise TrackingError(f"online_filter_weight needs the search features, which {type(self.branches).__name__} "
                                "does not return; use --tracker-set online_filter_weight=0")
        self.online_filter = None
        self._template = self._first_template = self._blended_template = None
        self._template_floor_log = 0.0
        self._window = None
        self._stride = None

    def set_template(self, template: np.ndarray, floor_log: float = 0.0) -> None:
        """Compute and keep the template features of a ``(C, E, E)`` or ``(1, C, E, E)`` tensor.

        ``floor_log`` is the log factor by which the region floor (``ModelConfig.min_region_frac``,
        ``geometry.region_floor_log``) enlarged the template's region; 0 without a floor.
        """
        self._template = self._first_template = self._blended_template = self._template_features(template)
        self._template_floor_log = float(floor_log)
        if self.config.online_filter_weight > 0:
            self.online_filter = OnlineCorrelationFilter(self.config.online_filter_rate)

    def blend_template(self, template: np.ndarray, rate: float) -> None:
        """Move the kept template features toward those of ``template`` by ``rate``.

        The search then uses ``anchor z_0 + (1 - anchor) z`` (``TrackerConfig.template_anchor``,
        ``z_0`` the template of :meth:`set_template`). The blend keeps the first template's floor
        factor: the floor only changes it for tiny targets.
        """
        if self._template is None:
            raise TrackingError("set_template() must be called before blend_template()")
        self._blended_template = (1.0 - rate) * self._blended_template + rate * self._template_features(template)
        anchor = self.config.template_anchor
        self._template = (anchor * self._first_template + (1.0 - anchor) * self._blended_template if anchor
                          else self._blended_template)

    def _template_features(self, template: np.ndarray):
        z = np.asarray(template, dtype=np.float32)
        if z.ndim == 3:
            z = z[None]
        if z.ndim != 4 or z.shape[0] != 1 or z.shape[-2:] != (self.exemplar_size, self.exemplar_size):
            raise TrackingError(
                f"template tensor must have shape (1, C, {self.exemplar_size}, {self.exemplar_size}), "
                f"got {z.shape}"
            )
        return self.branches.template(z)

    @property
    def has_template(self) -> bool:
        return self._template is not None

    def responses(self, search_tensors: np.ndarray) -> np.ndarray:
        """Raw ``(S, R, R)`` response maps, one per scale, before any post-processing."""
        return self._responses_and_scales(search_tensors)[0]

    def _responses_scales_features(self, search_tensors: np.ndarray):
        """Responses, scale maps (or None) and, with an online filter, the search features (else None)."""
        if self.online_filter is None:
            return (*self._responses_and_scales(search_tensors), None)
        return self.branches.responses_scales_and_features(
            self._template, self._checked_search(search_tensors), self.uses_scale_head)

    def _checked_search(self, search_tensors: np.ndarray) -> np.ndarray:
        """``search_tensors`` as float32, once the template and their shape are checked."""
        if self._template is None:
            raise TrackingError("set_template() must be called before locate()")
        x = np.asarray(search_tensors, dtype=np.float32)
        expected = (len(self.scales), self.instance_size, self.instance_size)
        if x.ndim != 4 or (x.shape[0], x.shape[2], x.shape[3]) != expected:
            raise TrackingError(
                f"search tensors must have shape ({expected[0]}, C, {expected[1]}, {expected[2]}) "
                f"(one per scale), got {x.shape}"
            )
        return x

    def _responses_and_scales(self, search_tensors: np.ndarray):
        x = self._checked_search(search_tensors)
        if self.uses_scale_head:
            return self.branches.responses_and_scales(self._template, x)
        return self.branches.responses(self._template, x), None

    def _prepare(self, response_size: int) -> None:
        if self._stride is not None:
            return
        if response_size < 2:
            raise TrackingError(
                f"the network returned a {response_size}x{response_size} response; at least 2x2 is "
                "needed to locate a peak (make instance_size larger than exemplar_size)"
            )
        self._stride = (self.instance_size - self.exemplar_size) / (response_size - 1)
        # Pre-weighted, so each step mixes it in with one in-place addition.
        window = cosine_window(response_size * self.config.response_upsample)
        self._window = (self.config.window_influence * window).astype(np.float32)

    def locate(
        self,
        search_tensors: np.ndarray,
        center,
        target_size,
        search_size,
        sensor_size=None,
        search_floor_log: float = 0.0,
    ) -> Location:
        """One search step.

        ``search_tensors`` is ``(S, C, I, I)``; tensor ``i`` covers the region of
        size ``search_size * self.scales[i]`` (sensor pixels, per axis) centred on
        ``center``. ``sensor_size = (width, height)`` clamps the result; ``None``
        leaves it unclamped. ``search_floor_log`` is the search region's log floor factor (as
        ``set_template``'s ``floor_log``): under a floor the crops no longer scale with their box,
        so the scale head's log size change gains it, less the template's, before
        ``scale_head_lr`` damps it.
        """
        cfg = self.config
        raw, scale_maps, features = self._responses_scales_features(search_tensors)
        self._prepare(raw.shape[-1])
        upsampled_side = raw.shape[-1] * cfg.response_upsample
        maps = np.stack([
            cv2.resize(r, (upsampled_side, upsampled_side), interpolation=cv2.INTER_CUBIC)
            for r in raw.astype(np.float32, copy=False)
        ])
        peaks = maps.reshape(len(maps), -1).max(axis=1)
        middle = len(self.scales) // 2
        penalised = peaks * np.where(np.arange(len(peaks)) == middle, 1.0, cfg.scale_penalty)
        scale_index = int(np.argmax(penalised))

        response = maps[scale_index]
        peak_score = float(peaks[scale_index])
        if features is not None and self.online_filter.samples >= ONLINE_FILTER_WARMUP:
            response = self._with_filter(response, features[scale_index], raw.shape[-1], upsampled_side)
        response -= response.min()
        response *= (1.0 - cfg.window_influence) / (float(response.sum()) + 1e-16)
        response += self._window
        row, col = np.unravel_index(int(np.argmax(response)), response.shape)

        centre_index = (upsampled_side - 1) / 2.0
        scale = float(self.scales[scale_index])
        pixels_per_instance = np.asarray(search_size, dtype=np.float64) * scale / self.instance_size
        disp_instance = np.array([col - centre_index, row - centre_index]) * self._stride / cfg.response_upsample
        cx, cy = np.asarray(center, dtype=np.float64) + disp_instance * pixels_per_instance

        size_change = np.full(2, (1.0 - cfg.scale_lr) + cfg.scale_lr * scale)
        # the upsampled pixel's position on the response grid (cv2.resize's pixel-centre mapping)
        cell = (np.array([row, col]) + 0.5) / cfg.response_upsample - 0.5
        if scale_maps is not None:
            size_change *= np.exp(cfg.scale_head_lr * (_bilinear(scale_maps[scale_index], *cell)
                                                   + search_floor_log - self._template_floor_log))
        if features is not None:
            # the located target on this update's feature grid: response cell + (F - R) / 2
            offset = (features.shape[-1] - raw.shape[-1]) / 2.0
            target_cells = np.asarray(target_size, dtype=np.float64) / pixels_per_instance / self._stride
            self.online_filter.update(features[scale_index], cell + offset, target_cells)
        w, h = np.asarray(target_size, dtype=np.float64) * size_change
        if sensor_size is not None:
            cx, cy, w, h = clamp_state(cx, cy, w, h, sensor_size, cfg.min_target_size)
        else:
            w, h = max(w, cfg.min_target_size), max(h, cfg.min_target_size)
        # the sidelobe statistic costs a pass over the map: only where it is the measure
        sidelobe = peak_to_sidelobe(raw[scale_index]) if cfg.confidence_measure == "sidelobe" else float("nan")
        return Location((float(cx), float(cy)), (float(w), float(h)), peak_score, scale_index,
                        located_confidence(peak_score, sidelobe, cfg.confidence_measure))

    def widened_instance_size(self, factor: float) -> int | None:
        """The side of a search tensor ``factor`` times as wide as the usual one at the same pixel
        scale, rounded so the network's stride tiles it; None before the first :meth:`locate`."""
        if self._stride is None:
            return None
        steps = round((self.instance_size * factor - self.exemplar_size) / self._stride)
        return int(self.exemplar_size + self._stride * max(steps, 1))

    def redetect(self, search_tensor: np.ndarray, center, search_size) -> tuple[tuple[float, float], float]:
        """The best match of the first template (the one :meth:`set_template` took, before any blend)
        in one wide ``(C, I', I')`` search tensor covering ``search_size`` sensor pixels around
        ``center``: ``(centre, peak logit)``. No cosine window, no filter: the peak may be anywhere."""
        if self._first_template is None:
            raise TrackingError("set_template() must be called before redetect()")
        x = np.asarray(search_tensor, dtype=np.float32)[None]
        raw = self.branches.responses(self._first_template, x)[0].astype(np.float32, copy=False)
        side = raw.shape[-1] * self.config.response_upsample
        response = cv2.resize(raw, (side, side), interpolation=cv2.INTER_CUBIC)
        row, col = np.unravel_index(int(np.argmax(response)), response.shape)
        centre_index = (side - 1) / 2.0
        pixels_per_instance = np.asarray(search_size, dtype=np.float64) / x.shape[-1]
        disp = np.array([col - centre_index, row - centre_index]) * self._stride / self.config.response_upsample
        cx, cy = np.asarray(center, dtype=np.float64) + disp * pixels_per_instance
        return (float(cx), float(cy)), float(response[row, col])

    def _with_filter(self, response: np.ndarray, features: np.ndarray, response_size: int,
                     upsampled_side: int) -> np.ndarray:
        """``response`` and the online filter's, each scaled to [0, 1], mixed by ``online_filter_weight``."""
        weight = self.config.online_filter_weight
        filtered = cv2.resize(self.online_filter.response(features, response_size),
                              (upsampled_side, upsampled_side), interpolation=cv2.INTER_CUBIC)
        return (1.0 - weight) * _unit_range(response) + weight * _unit_range(filtered)


def peak_to_sidelobe(response: np.ndarray, exclude: int = 2) -> float:
    """(peak - mean) / std of a response map's cells outside the ``(2 exclude + 1)``-square around its
    peak (Bolme et al.'s MOSSE measure): how far the peak stands out of the rest of the map."""
    row, col = np.unravel_index(int(np.argmax(response)), response.shape)
    side = np.ones(response.shape, dtype=bool)
    side[max(row - exclude, 0): row + exclude + 1, max(col - exclude, 0): col + exclude + 1] = False
    rest = response[side]
    if rest.size < 2:
        return float("nan")
    return float((response[row, col] - rest.mean()) / (rest.std() + 1e-6))


def _unit_range(values: np.ndarray) -> np.ndarray:
    low = float(values.min())
    return (values - low) / (float(values.max()) - low + 1e-12)


def _bilinear(maps: np.ndarray, row: float, col: float) -> np.ndarray:
    """``maps (K, R, R)`` read at the fractional cell ``(row, col)``, clamped to the grid."""
    size = maps.shape[-1]
    row, col = float(np.clip(row, 0, size - 1)), float(np.clip(col, 0, size - 1))
    r0, c0 = min(int(row), size - 2), min(int(col), size - 2)
    fr, fc = row - r0, col - c0
    top = maps[:, r0, c0] * (1 - fc) + maps[:, r0, c0 + 1] * fc
    bottom = maps[:, r0 + 1, c0] * (1 - fc) + maps[:, r0 + 1, c0 + 1] * fc
    return (top * (1 - fr) + bottom * fr).astype(np.float64)


def clamp_state(cx: float, cy: float, w: float, h: float, sensor_size, min_size: float):
    """Keep the centre on the sensor and the size within ``[min_size, sensor]``.

    Unlike :func:`siamevent.geometry.clamp_box` the box may overhang the border:
    a target leaving the view keeps its size and its centre stays on the edge, as
    in pysot's ``_bbox_clip``, instead of being pushed inward (which would drift).
    """
    width, height = sensor_size
    return (
        float(np.clip(cx, 0.0, width)),
        float(np.clip(cy, 0.0, height)),
        float(np.clip(w, min(min_size, width), width)),
        float(np.clip(h, min(min_size, height), height)),
    )
