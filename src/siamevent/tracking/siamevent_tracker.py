"""The online SiamEvent tracker (Chae, Wang, Yoon 2021, Sec. III and IV-A).

Per update at time ``t_k`` it

1. takes the window's events (``TrackerConfig.window_mode``; default ``(t_{k-1}, t_k]``),
2. asks the edge detector whether the target region holds enough events (with
   ``edge_detector_reach``, among the events the search reaches back to); if not,
   it returns the previous box at once (no embedding, no network),
3. embeds the search region at every scale (one embedding on the largest
   region's grid, resampled per scale: embedding is per pixel, so this equals
   embedding each scale on its own),
4. runs :class:`~siamevent.tracking.siamese_core.SiameseLocator` (SiamFC's search
   step) and returns the new box.

The template is embedded once, at init: from the target edge initialisation of
the first frame when a sequence has frames (``edge_init``), otherwise from the
events in ``(t_0 - template_window_us, t_0]``, or, when those do not show the target
(an event file or a live stream tracked from its first event), from the first update's
window that does (the box stays put until then); weights with a frames template
(``ModelConfig.template_input="frames"``) take the first frame's crop instead.
``template_update_rate`` then blends an event template toward each located update's target
region (a frames template stays as taken: the updates have no frame).

Robustness (each covered by tests/test_tracker.py):

* an empty window, or one with no events in the target region, keeps the box;
* an init box partly or wholly off the sensor is clipped: its centre moved onto
  the sensor, its size limited to ``[min_target_size, sensor]``; regions beyond
  the sensor embed as zeros (the paper's padding);
* a 2x2 box or one as large as the sensor tracks like any other (regions are
  resampled to the crop size whatever their extent);
* timestamps beyond the last event give empty windows, hence the last box;
* timestamps that do not increase raise :class:`~siamevent.errors.TrackingError`.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Iterable, Iterator

import numpy as np

from siamevent.crops import crop_region_events, resample, sampling_grid
from siamevent.errors import TrackingError
from siamevent.events import EventStream
from siamevent.geometry import check_box, density_cut, region_floor_log, search_region_size, target_region_size
from siamevent.geometry import density_limit, latest_in_region
from siamevent.motion import compensate_motion
from siamevent.tracking.base import EventTracker, TrackedBox, TrackResult, check_timestamps
from siamevent.tracking.confidence import decayed, located_confidence, reported_box
from siamevent.tracking.config import TrackerConfig, tracker_preset
from siamevent.tracking.edge_detector import EdgeDetector
from siamevent.tracking.siamese_core import SiameseLocator, clamp_state

class SiamEventTracker(EventTracker):
    """Track one target through an event stream with a trained ``SiamEventNet``.

    ``net`` must embed events (``net.representation`` is a module). ``branches``
    replaces the network run (e.g. an ``OnnxBranches`` loaded from exported
    files); by default it follows ``config.backend``.
    """

    name = "siamevent"

    def __init__(self, net, model_config, config: TrackerConfig | None = None, *, branches=None):
        if getattr(net, "representation", None) is None:
            raise TrackingError(
                "SiamEventTracker needs a network that embeds events; a frames network "
                "(representation='frames') belongs to the SiamFC-on-frames baseline"
            )
        from siamevent.representations import FastEmbedder

        self.config = config if config is not None else tracker_preset("paper")
        self.model_config = model_config
        self.net = net.eval()
        if self.config.num_threads:
            import torch

            torch.set_num_threads(self.config.num_threads)
        if self.config.redetect_below is not None and (self.config.backend == "onnx" or branches is not None):
            raise TrackingError("re-detection (redetect_below) searches a wider tensor than the exported graphs take; "
                                "track with the torch backend and one checkpoint, or drop redetect_below")
        if branches is None and self.config.backend == "onnx":
            from siamevent.tracking.onnx_backend import OnnxBranches

            branches = OnnxBranches.from_network(self.net, model_config, self.config.num_threads)
        self.embedder = FastEmbedder.from_module(self.net.representation)
        self.num_channels = int(self.net.representation.num_channels)
        self.frames_template = model_config.template_input == "frames"
        self.exemplar_size = int(model_config.exemplar_size)
        self.instance_size = int(model_config.instance_size)
        self.locator = SiameseLocator(
            branches if branches is not None else self.net, self.config,
            self.exemplar_size, self.instance_size,
        )
        self.edge_detector = EdgeDetector(self.config.edge_ratio) if self.config.edge_detector else None
        self._template_rule = self.edge_detector or EdgeDetector(self.config.edge_ratio)
        self._center = None
        self._size = None
        self._sensor = None
        self._t_last = None
        self._last_window = None  # (stream, t_from, t_to, events) of the last since_last window, for the reach
        self._confidence = 1.0  # of the last located update (the init box: 1)
        self._t_located = None
        #: None (template built at init), "none" (waiting for a window that shows the target)
        #: or "first_window" (built from that window)
        self.deferred_template: str | None = None
        self.num_updates = 0
        self.num_skipped = 0
        self.num_held = 0
        self.num_reach_only = 0  # searched only because the reach showed the target (edge_detector_reach)
        self.num_redetections = 0  # widened searches run (TrackerConfig.redetect_below)
        self.num_redetected = 0  # of which moved the box

    @classmethod
    def from_pretrained(cls, config: str = "fast", weights: str | os.PathLike | None = None,
                        device: str = "cpu", **overrides) -> "SiamEventTracker":
        """The tracker of preset ``config`` ("fast" or "paper") with its trained network.

        ``weights`` defaults to the checkpoint shipped in ``siamevent/weights/<config>/``; a
        list of checkpoints makes an ensemble (:meth:`ensemble`); ``device`` ("auto", "cpu"
        or "cuda", :func:`siamevent.devices.choose_device`) is where the torch network runs;
        ``overrides`` are :class:`TrackerConfig` fields (e.g. ``backend="onnx"``); with
        ``backend="onnx"``, ``weights`` may also be a folder ``siamevent export-onnx`` wrote.
        """
        from siamevent.devices import choose_device
        from siamevent.tracking.pretrained import load_pretrained

        tracker_config = tracker_preset(config, **overrides)
        where = choose_device(device)
        if isinstance(weights, (list, tuple)):
            return cls.ensemble(weights, tracker_config, where)
        if tracker_config.backend == "onnx" and weights is not None and os.path.isdir(weights):
            from siamevent.tracking.onnx_backend import load_export

            net, model_config, branches = load_export(weights, tracker_config.num_threads)
            return cls(net, model_config, tracker_config, branches=branches)
        net, model_config = load_pretrained(config, weights)
        return cls(net.to(where), model_config, tracker_config)

    @classmethod
    def ensemble(cls, weights, config: TrackerConfig, device="cpu") -> "SiamEventTracker":
        """One tracker searching with several checkpoints at once (their responses averaged;
        :mod:`siamevent.tracking.ensemble`). They must share embedding and crop sizes."""
        from siamevent.tracking.ensemble import EnsembleBranches
        from siamevent.tracking.pretrained import load_pretrained

        if config.backend == "onnx":
            raise TrackingError("an ensemble of checkpoints runs with the torch backend; drop backend=onnx "
                                "(--backend onnx) or track with one checkpoint")
        loaded = [(net.to(device), model) for net, model in (load_pretrained(weights=path) for path in weights)]
        nets, models = [net for net, _ in loaded], [model for _, model in loaded]
        return cls(nets[0], models[0], config, branches=EnsembleBranches(nets, models))

    # ------------------------------------------------------------------ state
    @property
    def box(self) -> tuple[float, float, float, float]:
        if self._center is None:
            raise TrackingError("the tracker has no target yet: call init() first")
        (cx, cy), (w, h) = self._center, self._size
        return cx - w / 2.0, cy - h / 2.0, w, h

    # ------------------------------------------------------------------ windows
    def window(self, stream: EventStream, t_prev: int, t_now: int) -> EventStream:
        cfg = self.config
        if cfg.window_mode == "since_last":
            events, start = self._since_last(stream, t_prev, t_now)
            if not cfg.reach_us:
                return events
            reach_from = t_now - cfg.reach_us
            if reach_from < t_prev and self._center is not None and self._under_cap(events):
                # Only now take the longer window: a dense window needs nothing before t_prev.
                events, start = self._reach_back(stream, reach_from, t_prev, t_now, events), reach_from
            self._last_window = (stream, start, t_now, events)
            return events
        if cfg.window_mode == "duration":
            return stream.slice_time_right_closed(t_now - cfg.window_duration_us, t_now)
        end = stream.search_time(t_now, "right")
        start = max(end - cfg.window_event_count, 0)
        return EventStream(stream.events[start:end], stream.width, stream.height)

    def _since_last(self, stream, t_prev: int, t_now: int) -> tuple[EventStream, int]:
        """The events of ``(t_prev, t_now]`` this update needs, and the time after which they are all there.

        With a density cap, only the window's latest events reach the search, and the edge
        detector stops counting once the threshold is passed; a reader that can give a window
        by its tail (``slice_time_tail``, a file read by :mod:`siamevent.events.streamed`) then
        reads only those, so boxes seconds apart need no more memory than boxes milliseconds apart.
        """
        tail = getattr(stream, "slice_time_tail", None)
        if tail is None or self.config.max_search_density <= 0 or self._center is None \
                or self.deferred_template == "none":
            return stream.slice_time_right_closed(t_prev, t_now), t_prev
        return tail(t_prev, t_now, self._deciding_start)

    def _deciding_start(self, x: np.ndarray, y: np.ndarray) -> int | None:
        """The index from which the window's latest events decide this update as the whole window
        would: they fill the density cap of the largest search region (so nothing earlier is
        embedded) and pass the edge detector's threshold; None when they do not."""
        search = self._largest_search(self._search_region())
        limit = density_limit(*search, self.config.max_search_density)
        found, start, _ = latest_in_region(x, y, *self._center, *search, limit + 1)
        if found <= limit:
            return None
        if self.edge_detector is not None:
            edge_start = self.edge_detector.deciding_start(x, y, self._center, self._size)
            if edge_start is None:
                return None
            start = min(start, edge_start)
        return start

    def _reach_back(self, stream, reach_from: int, t_prev: int, t_now: int, interval: EventStream) -> EventStream:
        """The events of ``(reach_from, t_now]``: from the previous window of the same stream where it
        ends at ``t_prev`` and starts early enough (a sparse scene reads each event once), else read."""
        last = self._last_window
        if last is None or last[0] is not stream or last[2] != t_prev or last[1] > reach_from:
            return stream.slice_time_right_closed(reach_from, t_now)
        older = last[3]
        older = older.events[older.search_time(reach_from, "right"):]
        return EventStream(np.concatenate([older, interval.events]), interval.width, interval.height)

    def init_events(self, stream: EventStream, t_us: int) -> EventStream:
        reach = max(self.config.template_window_us, self.config.template_reach)
        return stream.slice_time_right_closed(t_us - reach, t_us)

    def _window_start(self, events: EventStream, t_now: int) -> int:
        """Start t0 of the window ``(t0, t_now]`` that normalises event times."""
        cfg = self.config
        if cfg.window_mode == "since_last":
            return self._t_last
        if cfg.window_mode == "duration":
            return t_now - cfg.window_duration_us
        return events.t_first - 1 if len(events) else self._t_last

    # ------------------------------------------------------------------ tracking
    def init(self, events: EventStream, box, t_us: int, *, time_window=None) -> None:
        """Embed the template around ``box`` from ``events``.

        ``time_window = (t0, t1)`` normalises the template's event times; it
        defaults to ``(t_us - template_window_us, t_us)``, the window
        :meth:`init_events` selects.
        """
        if self.frames_template:
            raise TrackingError(
                "these weights take their template from the first frame (model template_input='frames'); "
                "track a sequence directory that has frames/, or use weights with an event template"
            )
        cx, cy, w, h = self._start(box, events.width, events.height, t_us)
        if time_window is not None:
            t0, t1 = time_window
        else:
            events, t0 = self._template_window(events, int(t_us))
            t1 = int(t_us)
        if self._too_few_for_a_template(events):
            # An event file or a live stream tracked from its first event has nothing before the
            # init time: the template waits for the first window that shows the target.
            self.deferred_template = "none"
            return
        template = self.embed_regions(events, (cx, cy), [self._target_region(w, h)], self.exemplar_size,
                                      int(t0), int(t1))
        self.locator.set_template(template, self._floor_log(w, h))

    def _template_window(self, events: EventStream, t_us: int) -> tuple[EventStream, int]:
        """The template's events of ``events`` and the time after which they lie: those of
        ``(t_us - template_window_us, t_us]``, or with a template reach (``template_reach_us``) and
        that window under the density cap in the target region, the latest events up to the cap
        from as far back as ``events`` (:meth:`init_events`) go."""
        start = t_us - self.config.template_window_us
        own = events.slice_time_right_closed(start, t_us) if len(events) and events.t_first <= start else events
        if not self.config.template_reach or own is events:
            return own, start
        cap = self.config.max_search_density
        region = self._target_region(*self._size)
        if density_cut(own.x, own.y, *self._center, *region, cap) > 0:
            return own, start  # the own window already fills the cap
        cut = density_cut(events.x, events.y, *self._center, *region, cap)
        kept = EventStream(events.events[cut:], events.width, events.height)
        return kept, min(int(kept.t_first) - 1, start) if len(kept) else start

    def _too_few_for_a_template(self, events: EventStream) -> bool:
        """The edge detector's rule (at most ``edge_ratio`` x the target region's area events in
        it, the paper's Eq. 3), applied whether or not the detector is on."""
        return len(events) == 0 or self._template_rule.is_static(events, self._center, self._size)

    def init_frame(self, frame: np.ndarray, box, t_us: int) -> None:
        """Take the template from the ``frame`` crop around ``box`` (weights with a frames template)."""
        from siamevent.crops import crop_image

        if not self.frames_template:
            raise TrackingError("these weights take an event template; call init() with the template's events")
        height, width = frame.shape[:2]
        cx, cy, w, h = self._start(box, width, height, t_us)
        crop = crop_image(frame, cx, cy, *self._target_region(w, h), self.exemplar_size)
        self.locator.set_template(np.ascontiguousarray(np.moveaxis(crop, -1, 0), dtype=np.float32),
                                  self._floor_log(w, h))

    def _start(self, box, width, height, t_us: int) -> tuple[float, float, float, float]:
        """Reset the state to the (clipped) ``box`` at ``t_us`` on a ``width`` x ``height`` sensor."""
        x, y, w, h = check_box(box, "init box")
        self._sensor = (int(width), int(height))
        if self._sensor[0] <= 0 or self._sensor[1] <= 0:
            raise TrackingError(
                f"the event stream has no sensor size ({width}x{height}); "
                "pass width/height when reading the events"
            )
        cx, cy, w, h = self._move_to((x, y, w, h), t_us)
        self._confidence, self._t_located = 1.0, int(t_us)
        self._velocity = np.zeros(2)  # pixels per microsecond (TrackerConfig.velocity_rate)
        self._event_blend_pending = False  # an event template still to blend in (TrackerConfig.event_template_share)
        self.deferred_template = None
        self._last_window = None
        self.num_updates = 0
        self.num_skipped = 0
        self.num_held = 0
        self.num_reach_only = 0
        self.num_redetections = 0
        self.num_redetected = 0
        return cx, cy, w, h

    @property
    def _min_region_side(self) -> float:
        """``ModelConfig.min_region_frac`` of this sensor's longer side, or ``TrackerConfig.min_region_px``
        where that is larger, in pixels."""
        return max(self.model_config.min_region_frac * max(self._sensor), self.config.min_region_px)

    def _floor_log(self, w: float, h: float) -> float:
        """How much (log) the region floor enlarges the region of a ``w`` x ``h`` target."""
        return region_floor_log(w, h, self._min_region_side)

    def _target_region(self, w: float, h: float) -> tuple[float, float]:
        """The template region of a ``w`` x ``h`` target, floored as the weights were trained."""
        return target_region_size(w, h, self._min_region_side)

    def _search_region(self) -> tuple[float, float]:
        """The search region (at scale 1) of the current target, floored as the weights were trained."""
        return search_region_size(*self._size, self.exemplar_size, self.instance_size, self._min_region_side)

    def _move_to(self, box, t_us: int) -> tuple[float, float, float, float]:
        """The target state at the checked ``box``, clamped to the sensor, at time ``t_us``."""
        x, y, w, h = box
        cx, cy, w, h = clamp_state(x + w / 2.0, y + h / 2.0, w, h, self._sensor, self.config.min_target_size)
        self._center, self._size = (cx, cy), (w, h)
        self._t_last = int(t_us)
        return cx, cy, w, h

    def place(self, box, t_us: int) -> None:
        """Put the target at ``box`` at time ``t_us``, keeping the template (one-step evaluation:
        ``experiments/one_step.py`` re-centres the tracker on the previous GT box before each update)."""
        if self._t_last is None:
            raise TrackingError("place() before init(): call init(events, box, t_us) first")
        self._move_to(check_box(box, "place box"), t_us)

    def tracked_box(self, confidence: float | None = None) -> TrackedBox:
        """The current box with ``confidence`` (default: the last located update's, decayed to now)
        and the state they give (:mod:`siamevent.tracking.confidence`)."""
        if confidence is None:
            confidence = self._decayed_confidence()
        return reported_box(self.box, confidence, self._sensor, self.config)

    def _decayed_confidence(self) -> float:
        """The last located update's confidence, halved per ``confidence_half_life_us`` since then."""
        return decayed(self._confidence, self._t_last - self._t_located, self.config.confidence_half_life_us)

    def update(self, events: EventStream, t_us: int) -> TrackedBox:
        if self._t_last is None:
            raise TrackingError("update() before init(): call init(events, box, t_us) first")
        t_us = int(t_us)
        if t_us <= self._t_last:
            raise TrackingError(
                f"update time {t_us} us does not follow the previous time {self._t_last} us; "
                "timestamps must increase strictly"
            )
        t0 = self._window_start(events, t_us)
        reached, events = events, self._own_window(events, t0)
        self._t_last = t_us
        self.num_updates += 1
        if self.deferred_template == "none":
            return self._take_template(events, t0, t_us)
        if self._event_blend_pending:
            self._blend_event_template(events, t0, t_us)
        own_window_static = self._static(events)
        if own_window_static and (not self.config.edge_detector_reach or reached is events or self._static(reached)):
            self.num_skipped += 1
            held = self._decayed_confidence()
            if len(events) and self._redetects(held):
                self._redetect(events, self._search_region(), t0, t_us, held)
            return self.tracked_box()
        search_size = self._search_region()
        if reached is not events:
            events, t0 = reached, min(t0, t_us - self.config.reach_us)
        held_center = self._center
        if self.config.velocity_rate > 0:
            self._center = self._predicted_center(t_us, search_size)
        events, t0 = self.cap_search_density(events, search_size, t0)
        tensors = self.search_tensors(events, search_size, t0, t_us)
        location = self.locator.locate(tensors, self._center, self._size, search_size, self._sensor,
                                       search_floor_log=self._floor_log(*self._size))
        self._center = held_center
        confidence = location.confidence
        if self.config.min_peak_logit is not None and location.peak_score < self.config.min_peak_logit:
            self.num_held += 1
            return self.tracked_box(min(confidence, self._decayed_confidence()))
        self._center, self._size = location.center, location.target_size
        if own_window_static:
            # Searched only because the reach shows the target: the box follows, but this update's own
            # window is as empty as a skipped one's, so its confidence decays as a skipped one's would
            # (a target that has left the view must still be reported lost).
            self.num_reach_only += 1
            return self.tracked_box(min(confidence, self._decayed_confidence()))
        if self.config.velocity_rate > 0:
            measured = (np.asarray(location.center) - np.asarray(held_center)) / (t_us - self._t_located)
            self._velocity += self.config.velocity_rate * (measured - self._velocity)
        self._confidence, self._t_located = confidence, t_us
        if self._redetects(confidence):
            self._redetect(events, search_size, t0, t_us, confidence)
        # A frames template's branch takes image crops, and an update has only events: it stays.
        if self.config.template_update_rate > 0 and not self.frames_template:
            template = self.embed_regions(events, self._center, [self._target_region(*self._size)],
                                          self.exemplar_size, t0, t_us)
            self.locator.blend_template(template, self.config.template_update_rate)
        return self.tracked_box()

    def _predicted_center(self, t_us: int, search_size) -> tuple[float, float]:
        """Where the velocity estimate puts the target at ``t_us``: the last located centre moved by
        velocity x elapsed time, at most half the search region per axis, kept on the sensor."""
        reach = np.asarray(search_size, dtype=np.float64) / 2.0
        shift = np.clip(self._velocity * (t_us - self._t_located), -reach, reach)
        cx, cy = np.asarray(self._center, dtype=np.float64) + shift
        width, height = self._sensor
        return float(np.clip(cx, 0.0, width)), float(np.clip(cy, 0.0, height))

    def _static(self, window: EventStream) -> bool:
        """Whether ``window`` holds too few events in the target region for a search (the edge detector)."""
        return len(window) == 0 or (self.edge_detector is not None
                                    and self.edge_detector.is_static(window, self._center, self._size))

    def _redetects(self, confidence: float) -> bool:
        return self.config.redetect_below is not None and confidence < self.config.redetect_below

    def _redetect(self, events: EventStream, search_size, t0: int, t_us: int, confidence: float) -> None:
        """Search ``redetect_scale`` x the search region for the first template; move there when the
        match is confident enough (``TrackerConfig.redetect_accept``) and more so than ``confidence``."""
        side = self.locator.widened_instance_size(self.config.redetect_scale)
        if side is None:
            return
        factor = side / self.instance_size
        wide = (search_size[0] * factor, search_size[1] * factor)
        tensor = self.embed_regions(events, self._center, [wide], side, t0, t_us)[0]
        center, peak = self.locator.redetect(tensor, self._center, wide)
        found = located_confidence(peak, float("nan"), "peak")
        self.num_redetections += 1
        accept = self.config.redetect_accept if self.config.redetect_accept is not None else self.config.redetect_below
        if found >= accept and found > confidence:
            cx, cy, w, h = clamp_state(*center, *self._size, self._sensor, self.config.min_target_size)
            self._center, self._size = (cx, cy), (w, h)
            self._confidence, self._t_located = found, t_us
            self.num_redetected += 1

    def _own_window(self, events: EventStream, t0: int) -> EventStream:
        """The events of ``(t0, t_now]`` of a window that reaches back further (``search_reach_us``)."""
        if not self.config.reach_us or len(events) == 0 or events.t_first > t0:
            return events
        return EventStream(events.events[events.search_time(t0, "right"):], events.width, events.height)

    def _take_template(self, events: EventStream, t0: int, t_us: int) -> TrackedBox:
        """The deferred template: from this window's events around the init box, once they show it.

        The box stays where it was (this window is the template); until a window holds enough
        events in the target region, updates keep the box and count as skipped.
        """
        if self._too_few_for_a_template(events):
            self.num_skipped += 1
            return self.tracked_box()
        template = self.embed_regions(events, self._center, [self._target_region(*self._size)], self.exemplar_size,
                                      t0, t_us)
        self.locator.set_template(template, self._floor_log(*self._size))
        self.deferred_template = "first_window"
        self._confidence, self._t_located = 1.0, t_us
        return self.tracked_box()

    def cap_search_density(self, events: EventStream, search_size, t0: int) -> tuple[EventStream, int]:
        """The window's latest events, cut so the largest search region holds at most
        ``max_search_density`` events per pixel, and the start time of what is kept."""
        cap = self.config.max_search_density
        if cap <= 0:
            return events, t0
        start = density_cut(events.x, events.y, *self._center, *self._largest_search(search_size), cap)
        if start == 0:
            return events, t0
        kept = EventStream(events.events[start:], events.width, events.height)
        return kept, max(int(kept.t_first) - 1, t0)

    def _largest_search(self, search_size) -> tuple[float, float]:
        scale = max(self.locator.scales)
        return search_size[0] * scale, search_size[1] * scale

    def _under_cap(self, events: EventStream) -> bool:
        """Whether the largest search region around the current box holds no more events than the cap."""
        search_size = self._search_region()
        return density_cut(events.x, events.y, *self._center, *self._largest_search(search_size),
                           self.config.max_search_density) == 0

    def search_tensors(self, events: EventStream, search_size, t0: int, t1: int) -> np.ndarray:
        """``(S, C, I, I)`` search crops around the current centre, one per scale."""
        sw, sh = search_size
        sizes = [(sw * scale, sh * scale) for scale in self.locator.scales]
        return self.embed_regions(events, self._center, sizes, self.instance_size, t0, t1,
                                  compensate=self.config.motion_compensation)

    def embed_regions(self, events: EventStream, center, sizes, out_size: int, t0: int, t1: int, *,
                      compensate: bool = False) -> np.ndarray:
        """``(len(sizes), C, out, out)`` crops of nested regions centred on ``center``.

        The events are embedded once, on the grid of the largest region, and
        every region is resampled from that one grid in a single ``grid_sample``
        call with the sample points of :mod:`siamevent.crops`. The embedding is
        per pixel, so this equals embedding each region on its own.
        """
        import torch

        cx, cy = center
        largest_w = max(w for w, _ in sizes)
        largest_h = max(h for _, h in sizes)
        region = crop_region_events(events, cx, cy, largest_w, largest_h, out_size, t0=t0, t1=t1)
        if region.grid_width == 0 or region.grid_height == 0:
            return np.zeros((len(sizes), self.num_channels, out_size, out_size), dtype=np.float32)
        if compensate:
            region = compensate_motion(region, t1)
        grid = self.embedder(region.x, region.y, region.t, region.p,
                             region.grid_height, region.grid_width, t0, t1)
        points = np.stack([
            sampling_grid((cx, cy, rw, rh), out_size, region.origin_x, region.origin_y,
                          region.grid_width, region.grid_height)
            for rw, rh in sizes
        ])
        grids = torch.from_numpy(np.ascontiguousarray(grid, dtype=np.float32))[None]
        with torch.inference_mode():
            crops = resample(grids.expand(len(sizes), *grids.shape[1:]), torch.from_numpy(points))
        return crops.numpy()

    def track(self, stream: EventStream, init_box, timestamps_us: Iterable[int]) -> Iterator[tuple]:
        """Yield ``(t_us, box, compute_s)`` per timestamp; the first is the (clipped) init box."""
        ts = check_timestamps(list(timestamps_us))
        start = time.perf_counter()
        self.init(self.init_events(stream, int(ts[0])), init_box, int(ts[0]))
        yield int(ts[0]), self.tracked_box(1.0), time.perf_counter() - start
        yield from self.follow(stream, ts)

    def init_sequence(self, sequence, stream: EventStream, box, t_us: int) -> str:
        """The first frame's crop with a frames template; else the paper's target edge
        initialisation when enabled and the sequence has the frame; else the events before ``t_us``."""
        if self.frames_template:
            frame = self.sequence_frame(sequence, t_us)
            if frame is None:
                raise TrackingError(
                    f"{sequence.path}: has no frame at the init time {t_us} us, and these weights take their "
                    "template from the first frame (model template_input='frames')"
                )
            self.init_frame(frame, box, t_us)
            return "frame"
        if self.config.edge_init:
            events, window = self.edge_init_template(sequence, box, t_us)
            if events is not None:
                self.init(events, box, t_us, time_window=window)
                if self.config.event_template_share > 0 and self.deferred_template is None:
                    events, t0 = self._template_window(self.init_events(stream, t_us), t_us)
                    self._event_blend_pending = True
                    self._blend_event_template(events, t0, t_us)
                return "edge_init"
        return super().init_sequence(sequence, stream, box, t_us)

    def _blend_event_template(self, events: EventStream, t0: int, t_us: int) -> None:
        """Blend the template of ``events`` (those of ``(t0, t_us]``) into the edge template's features by
        ``event_template_share`` once, when they show the target: the events before the init time, or
        where those do not (a sequence whose events start at its first frame), the first update's
        window that does."""
        if not self._event_blend_pending or self._too_few_for_a_template(events):
            return
        template = self.embed_regions(events, self._center, [self._target_region(*self._size)], self.exemplar_size,
                                      t0, t_us)
        self.locator.blend_template(template, self.config.event_template_share)
        self._event_blend_pending = False

    def edge_init_template(self, sequence, box, t_us: int, direction: tuple[float, float] | None = None):
        """``(events, window)`` of the target edge initialisation of the sequence's frame at ``t_us``,
        or ``(None, None)`` when the sequence has no frame at that time; ``direction`` sweeps in a
        straight line instead of the paper's path (``target_edge_events``)."""
        from siamevent.simulator.edge_init import target_edge_events

        frame = self.sequence_frame(sequence, t_us)
        if frame is None:
            return None, None
        # The sweep spans the template window, as in the training pairs
        # (siamevent.training.pairs), so template times normalise the same way.
        span = self.config.template_window_us
        events = target_edge_events(frame, box, t_us=t_us, duration_us=span,
                                    min_shift_px=self.config.edge_init_min_shift_px, direction=direction)
        return events, (t_us - span, t_us)

    @staticmethod
    def sequence_frame(sequence, t_us: int) -> np.ndarray | None:
        """The sequence's BGR frame at GT time ``t_us``, or None when it has none there."""
        import cv2

        rows = np.flatnonzero(sequence.timestamps_us == t_us)
        if not sequence.has_frames or len(rows) == 0:
            return None
        path = sequence.frame_paths()[int(rows[0])]
        frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if frame is None:
            raise TrackingError(f"{path}: unreadable image; the tracker's template needs the first frame")
        return frame

    def track_sequence(self, sequence, init_box=None, timestamps_us=None) -> TrackResult:
        ts = sequence.timestamps_us if timestamps_us is None else check_timestamps(timestamps_us)
        box = sequence.init_box if init_box is None else init_box
        stream = sequence.events()
        start = time.perf_counter()
        template = self.init_sequence(sequence, stream, box, int(ts[0]))
        first = (int(ts[0]), self.tracked_box(1.0), time.perf_counter() - start)
        return self.collect(itertools.chain([first], self.follow(stream, ts)), template=template)

    def collect(self, rows, **info) -> TrackResult:
        """Run :meth:`track`'s iterator ``rows`` to the end into a :class:`TrackResult`."""
        rows = list(rows)  # the update counters are final only once the iterator is spent
        if self.deferred_template is not None:
            info = {**info, "template": self.deferred_template}
        return TrackResult.from_rows(rows, **info, updates=self.num_updates, skipped=self.num_skipped,
                                    held=self.num_held, reach_only=self.num_reach_only,
                                    redetections=self.num_redetections, redetected=self.num_redetected)
