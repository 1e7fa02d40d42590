"""Online-tracking hyper-parameters: :class:`TrackerConfig` and its named presets.

The search constants are SiamFC's (Bertinetto et al. 2016, as in siamfc-pytorch),
which SiamEvent inherits; the edge-detector ratio (0.05) and the cosine-window
influence (0.176) are the values the SiamEvent paper states.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from siamevent.config import StrictConfig
from siamevent.errors import ConfigError


@dataclass(frozen=True)
class TrackerConfig(StrictConfig):
    """How the tracker searches, scales, windows events and skips static scenes.

    Window modes (which events update ``k`` at time ``t_k`` sees):

    * ``since_last`` - the events in ``(t_{k-1}, t_k]`` (the paper's online process);
    * ``duration`` - the events in ``(t_k - window_duration_us, t_k]``;
    * ``count`` - the last ``window_event_count`` events of the stream at or before ``t_k``.

    The template of a recording without frames is built from the events in
    ``(t_0 - template_window_us, t_0]`` before the init time ``t_0``; with edge
    initialisation the virtual-camera sweep spans that same window.
    """

    #: scales searched per update; SiamFC uses 3 (one below, one at, one above the current size)
    num_scales: int = 3
    scale_step: float = 1.0375
    #: factor applied to the responses of the non-unit scales, so size changes need evidence
    scale_penalty: float = 0.9745
    #: how far the target size moves toward the winning scale (0 = never, 1 = at once)
    scale_lr: float = 0.59
    #: with a network that has a scale head (``ModelConfig.scale_head``): each update multiplies
    #: the width and height by exp(scale_head_lr x the head's log change at the peak), on top of
    #: any scale search; 0 leaves the head unused. A network without the head ignores it
    scale_head_lr: float = 0.0
    #: weight of the cosine (Hann) displacement prior mixed into the normalised response
    window_influence: float = 0.176
    #: bicubic upsampling factor of the response map (17 -> 272 in SiamFC)
    response_upsample: int = 16
    #: skip the update (keep the box, run no embedding or network) when the target
    #: region holds too few events
    edge_detector: bool = True
    #: skip when the region holds <= edge_ratio x (region area in pixels) events
    edge_ratio: float = 0.05
    #: build the template from the simulated target edges of the first frame when a
    #: sequence has frames (the paper's target edge initialisation)
    edge_init: bool = True
    #: with edge initialisation: the share of the template of the events before the init time (what a
    #: recording without frames starts from) blended into the edge template's features, when those
    #: events show the target; 0 = the edge template alone (the paper)
    event_template_share: float = 0.0
    #: floor (pixels) under the edge initialisation's sweep of 0.01 (w + h): the
    #: network must have been trained with the same (``PairConfig.edge_init_min_shift_px``)
    edge_init_min_shift_px: float = 0.0
    #: warp each search window's events to its end along the global motion that sharpens them
    #: most (contrast maximisation, :mod:`siamevent.motion`); the network must have been trained
    #: so (``PairConfig.motion_compensation``)
    motion_compensation: bool = False
    window_mode: Literal["since_last", "duration", "count"] = "since_last"
    #: cap on the search region's event density (events per pixel); 0 = no cap. When the
    #: window holds more, only its latest events up to the cap are embedded (the edge
    #: detector still counts the whole window)
    max_search_density: float = 0.0
    #: with ``since_last`` windows and a density cap: when the update's window holds fewer than
    #: the cap's events in the search region (a small or slow target), the search also takes
    #: earlier events, back to at most this long before the update time, up to the cap; the
    #: edge detector still judges the update's own window. 0 = the window only; without a cap
    #: or with another window mode it has no effect (:attr:`reach_us`)
    search_reach_us: int = 0
    #: with a search reach in effect (:attr:`reach_us`): the edge detector judges the events the search
    #: reaches back to, not the update's own window, so a small or slow target whose own window holds
    #: too few events is still searched for (the box is otherwise held while the target moves on)
    edge_detector_reach: bool = False
    #: keep the previous box when the winning response peak (a logit: the network's
    #: target/background decision is at 0) is below this; None always moves (SiamFC)
    min_peak_logit: float | None = None
    #: after each located update, blend the template features toward those of the
    #: target region in that update's window: z <- (1 - rate) z + rate z_new (0 keeps the
    #: init template, as SiamFC and the paper do). The edge-initialisation template sees
    #: a sub-pixel sweep; the updates see real motion, so their events look different
    template_update_rate: float = 0.0
    #: with ``template_update_rate``: the share of the init template in the template the search
    #: uses, z_used = anchor z_0 + (1 - anchor) z, so no run of updates can move it further than
    #: ``1 - anchor`` of the way from the first template (drift onto the background or a
    #: distractor is what the update risks). 0 uses the blended template alone
    template_anchor: float = 0.0
    #: share of an online correlation filter's response in the winning scale's map
    #: (:mod:`siamevent.tracking.online_filter`): a filter learnt on the search features of the
    #: located updates, which learns what this video's background looks like; 0 = off (SiamFC)
    online_filter_weight: float = 0.0
    #: with ``online_filter_weight``: how far the filter moves toward each located update's sample
    online_filter_rate: float = 0.01
    window_duration_us: int = 20_000
    window_event_count: int = 20_000
    #: the template's time window; 20 ms, like the training pairs' ``PairConfig.template_window_us``
    template_window_us: int = 20_000
    #: a robust start for a template from events (no edge initialisation): with a density cap, when the
    #: template window holds fewer events in the target region than the cap allows there, the template
    #: takes earlier events too, the latest up to the cap, back to at most this long before the init time
    #: (as ``search_reach_us`` does for the search). 0 = the template window only
    template_reach_us: int = 0
    #: "torch" runs the network with PyTorch; "onnx" runs the exported branches with onnxruntime
    backend: Literal["torch", "onnx"] = "torch"
    #: smallest width/height (pixels) the tracked box may shrink to
    min_target_size: float = 2.0
    #: what each located update's confidence (:mod:`siamevent.tracking.confidence`) is read from:
    #: "peak" squashes the winning response peak (a logit) with the logistic function; "sidelobe"
    #: squashes how far that peak stands out of the rest of its map (peak to sidelobe ratio)
    confidence_measure: Literal["peak", "sidelobe"] = "peak"
    #: a box whose confidence is below this is reported "uncertain" (chosen on `val`, docs/tracking.md,
    #: "Confidence and state")
    uncertain_below: float = 0.58
    #: a box whose confidence is below this is reported "lost"; at most ``uncertain_below``
    lost_below: float = 0.52
    #: an update that does not search (too few events in the target region, or a held peak) keeps the
    #: box, and its confidence halves for each this many microseconds since the last located update
    confidence_half_life_us: int = 200_000
    #: re-detection: when an update's confidence falls below this, search a region ``redetect_scale``
    #: times as wide (same pixel scale) for the first template, and move there when that match's
    #: confidence is at least ``redetect_accept`` and above the update's; an update skipped for too
    #: few events in the target region searches so too once its decayed confidence is below this.
    #: None = off
    redetect_below: float | None = None
    #: with ``redetect_below``: the confidence a widened search's match needs to move the box; None
    #: takes ``redetect_below``
    redetect_accept: float | None = None
    #: with ``redetect_below``: the widened search region's side, in usual search regions
    redetect_scale: float = 2.0
    #: floor (pixels) under the geometric-mean side of the target region (and so of the search region,
    #: at the same pixel scale), on top of the weights' own floor (``ModelConfig.min_region_frac``):
    #: a target of a few pixels is searched for in a wider patch of the sensor, seen smaller. 0 = none
    min_region_px: float = 0.0
    #: a constant-velocity motion prior: each located update moves the velocity estimate toward its
    #: displacement per unit time by this rate, and the next search (and its cosine window) is centred
    #: where that velocity predicts the target, not on the last box. 0 = centred on the last box (SiamFC)
    velocity_rate: float = 0.0
    #: threads for torch / onnxruntime; 0 keeps the library default (all cores). On a
    #: machine shared with other busy processes use 1: a parallel region waits for
    #: its slowest thread, and descheduled threads made the fast network's torch
    #: forward 118 ms on 2 threads against 25 ms on 1 (docs/performance.md, "Tracking")
    num_threads: int = 0

    @property
    def reach_us(self) -> int:
        """The search reach in effect: ``search_reach_us`` with ``since_last`` windows and a cap, else 0."""
        return self.search_reach_us if self.window_mode == "since_last" and self.max_search_density > 0 else 0

    @property
    def template_reach(self) -> int:
        """The template reach in effect: ``template_reach_us`` with a density cap, else 0."""
        return self.template_reach_us if self.max_search_density > 0 else 0

    def __post_init__(self):
        if self.num_scales < 1:
            raise ConfigError(f"TrackerConfig.num_scales must be >= 1, got {self.num_scales}")
        if self.scale_step < 1.0:
            raise ConfigError(f"TrackerConfig.scale_step must be >= 1, got {self.scale_step}")
        if not 0.0 < self.scale_penalty <= 1.0:
            raise ConfigError(f"TrackerConfig.scale_penalty must be in (0, 1], got {self.scale_penalty}")
        if not 0.0 <= self.scale_lr <= 1.0:
            raise ConfigError(f"TrackerConfig.scale_lr must be in [0, 1], got {self.scale_lr}")
        if not 0.0 <= self.scale_head_lr <= 1.0:
            raise ConfigError(f"TrackerConfig.scale_head_lr must be in [0, 1], got {self.scale_head_lr}")
        if not 0.0 <= self.window_influence <= 1.0:
            raise ConfigError(
                f"TrackerConfig.window_influence must be in [0, 1], got {self.window_influence}"
            )
        if self.response_upsample < 1:
            raise ConfigError(
                f"TrackerConfig.response_upsample must be >= 1, got {self.response_upsample}"
            )
        if not 0.0 <= self.template_update_rate <= 1.0:
            raise ConfigError(
                f"TrackerConfig.template_update_rate must be in [0, 1], got {self.template_update_rate}"
            )
        if not 0.0 <= self.online_filter_weight <= 1.0:
            raise ConfigError(f"TrackerConfig.online_filter_weight must be in [0, 1], got {self.online_filter_weight}")
        if not 0.0 < self.online_filter_rate <= 1.0:
            raise ConfigError(f"TrackerConfig.online_filter_rate must be in (0, 1], got {self.online_filter_rate}")
        if not 0.0 <= self.template_anchor <= 1.0:
            raise ConfigError(f"TrackerConfig.template_anchor must be in [0, 1], got {self.template_anchor}")
        if not self.edge_init_min_shift_px >= 0:
            raise ConfigError(
                f"TrackerConfig.edge_init_min_shift_px must be >= 0, got {self.edge_init_min_shift_px}"
            )
        if self.max_search_density < 0:
            raise ConfigError(
                f"TrackerConfig.max_search_density must be >= 0, got {self.max_search_density}"
            )
        if self.template_reach_us < 0:
            raise ConfigError(f"TrackerConfig.template_reach_us must be >= 0, got {self.template_reach_us}")
        if self.search_reach_us < 0:
            raise ConfigError(f"TrackerConfig.search_reach_us must be >= 0, got {self.search_reach_us}")
        if self.edge_ratio < 0:
            raise ConfigError(f"TrackerConfig.edge_ratio must be >= 0, got {self.edge_ratio}")
        for name in ("window_duration_us", "window_event_count", "template_window_us"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"TrackerConfig.{name} must be positive, got {getattr(self, name)}")
        if self.min_target_size <= 0:
            raise ConfigError(
                f"TrackerConfig.min_target_size must be positive, got {self.min_target_size}"
            )
        if not 0.0 <= self.lost_below <= self.uncertain_below <= 1.0:
            raise ConfigError(f"TrackerConfig needs 0 <= lost_below <= uncertain_below <= 1, got lost_below="
                              f"{self.lost_below}, uncertain_below={self.uncertain_below}")
        if self.redetect_below is not None and not 0.0 <= self.redetect_below <= 1.0:
            raise ConfigError(f"TrackerConfig.redetect_below must be in [0, 1] or null, got {self.redetect_below}")
        if self.redetect_accept is not None and not 0.0 <= self.redetect_accept <= 1.0:
            raise ConfigError(f"TrackerConfig.redetect_accept must be in [0, 1] or null, got {self.redetect_accept}")
        if self.redetect_scale < 1.0:
            raise ConfigError(f"TrackerConfig.redetect_scale must be >= 1, got {self.redetect_scale}")
        if self.confidence_half_life_us <= 0:
            raise ConfigError(f"TrackerConfig.confidence_half_life_us must be positive, got {self.confidence_half_life_us}")
        if not 0.0 <= self.event_template_share <= 1.0:
            raise ConfigError(f"TrackerConfig.event_template_share must be in [0, 1], got {self.event_template_share}")
        if not self.min_region_px >= 0:
            raise ConfigError(f"TrackerConfig.min_region_px must be >= 0, got {self.min_region_px}")
        if not 0.0 <= self.velocity_rate <= 1.0:
            raise ConfigError(f"TrackerConfig.velocity_rate must be in [0, 1], got {self.velocity_rate}")
        if self.num_threads < 0:
            raise ConfigError(f"TrackerConfig.num_threads must be >= 0, got {self.num_threads}")


_PRESETS = {
    # The paper's tracker: SiamFC's 3-scale search with the SiamEvent edge detector.
    "paper": {},
    # One scale: a third of the per-update network work, at the cost of a fixed box size.
    # The density cap keeps real videos' dense windows near the densities the shipped
    # network was trained on (docs/tracking.md, "One update"). A cosine window a little
    # stronger than the paper's 0.176 was chosen on `val` with the shipped weights
    # (docs/results.md, "What was tried"). A window too sparse to fill the cap reaches back up to
    # 300 ms for the search (small or slow targets; chosen on `val`).
    # The shipped network's scale head moves the size by 5 % of its estimate per update (chosen on
    # `val`); a network without the head keeps its first size.
    # The template moves 1 % of the way toward each located update's target region (chosen on `val`
    # with the shipped weights). An online correlation filter on the
    # search features takes a fifth of the map (chosen on `val`). The edge detector judges the events the
    # search reaches back to, so a sparse target that moves on is followed (chosen on the 27-video `val`).
    "fast": {"num_scales": 1, "max_search_density": 0.15, "window_influence": 0.22, "search_reach_us": 300_000,
             "scale_head_lr": 0.05, "template_update_rate": 0.01, "online_filter_weight": 0.2,
             "edge_detector_reach": True},
}

TRACKER_PRESETS = tuple(_PRESETS)


def tracker_preset(name: str, **overrides) -> TrackerConfig:
    """The named preset (``"paper"`` or ``"fast"``) with ``overrides`` applied."""
    if name not in _PRESETS:
        raise ConfigError(f"unknown tracker preset {name!r}; choose one of {list(_PRESETS)}")
    return TrackerConfig.from_dict({**_PRESETS[name], **overrides}, where=f"tracker preset {name!r}")


def parse_tracker_overrides(assignments: list[str]) -> dict:
    """``["key=value", ...]`` (values parsed as YAML) -> :class:`TrackerConfig` overrides.

    Keys and values are checked at once, so a typo fails before any tracking starts.
    """
    from siamevent.config import parse_override_value

    overrides = {}
    for item in assignments:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--tracker-set {item!r}: expected key=value, e.g. max_search_density=0.15")
        overrides[key.strip()] = parse_override_value(raw, "--tracker-set", item)
    TrackerConfig.from_dict(overrides, where="--tracker-set")
    return overrides
