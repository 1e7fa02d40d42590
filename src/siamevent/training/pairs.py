"""Training pairs: a template from events in [t1, t2] and a search from events in [t3, t4].

Both come from one sequence (a procedural scene rendered on the fly, or a
sequence directory on disk). The template is centred on the target box at t2,
the search on the box at t4 (0 < t4 - t2 <= ``max_gap_us``, and
t3 >= t2 - ``max_overlap_us``). Each crop centre is shifted by up to
``max_shift_px`` crop pixels and each region side stretched by up to
``max_stretch``, as siamfc-pytorch's RandomStretch + RandomCrop do; the label stays
at the response centre, so the shift is noise of at most half a response cell.

Determinism: pair ``i`` of epoch ``e`` depends only on ``(seed, e, i)`` (and the
scene it falls in on ``(seed, e, i // pairs_per_scene)``), never on worker,
process or call order: resumed and distributed runs see exactly the same pairs.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from siamevent.crops import RegionEvents, crop_image, crop_region_events, region_grid
from siamevent.errors import SequenceError
from siamevent.events import EventStream
from siamevent.geometry import density_cut, region_floor_log, search_region_size, target_region_size
from siamevent.motion import compensate_motion
from siamevent.training.config import ExperimentConfig

#: tries to find a pair with at least ``min_events`` events in both crops before taking the last
MAX_ATTEMPTS = 20
#: procedural scenes kept in memory per process (consecutive pair indices share a scene)
SCENE_CACHE_SIZE = 2
#: edge-initialised templates kept per process (one per GT row; a few thousand events each)
EDGE_CACHE_SIZE = 20_000


@dataclass(frozen=True)
class TrainingPair:
    """One sample: events (``RegionEvents``) or image crops (``(3, S, S)`` float32, frames mode)."""

    template: RegionEvents | np.ndarray
    search: RegionEvents | np.ndarray
    template_window: tuple[int, int]
    search_window: tuple[int, int]
    sequence: str
    #: (distillation) the frames' crops of the same two regions, ``(3, S, S)`` float32
    template_image: np.ndarray | None = None
    search_image: np.ndarray | None = None
    #: (augmentation) mirror both crops left-right once embedded (``PairConfig.flip_prob``)
    flip: bool = False
    #: (augmentation) mirror both crops top-bottom once embedded (``PairConfig.vflip_prob``)
    flip_vertical: bool = False
    #: the search region does not hold the target: every response cell is background
    #: (``PairConfig.negative_fraction``)
    negative: bool = False
    #: (scale head) log(true / cut-for) of the target's width and height in the search region
    #: (``PairConfig.size_jitter``)
    size_log_change: tuple[float, float] = (0.0, 0.0)


@dataclass
class Track:
    """What pairs need from a sequence: events, GT rows and (optionally) a frame per GT row."""

    name: str
    events: EventStream
    boxes: np.ndarray
    timestamps_us: np.ndarray
    frames: object | None  # indexable by GT row -> BGR uint8 image, or None
    #: a scene generated for a few pairs only, not worth simulating every row's edges for
    procedural: bool = False

    def frame(self, row: int) -> np.ndarray | None:
        return None if self.frames is None else self.frames[row]

    @property
    def longer_side(self) -> int:
        """The sensor's longer side in pixels (of the frames where a frames track has no events)."""
        if self.events is not None:
            return max(self.events.width, self.events.height)
        return max(self.frame(int(self.valid_rows[0])).shape[:2])

    @property
    def valid_rows(self) -> np.ndarray:
        """GT rows with a finite box of positive size."""
        return np.flatnonzero(np.all(np.isfinite(self.boxes), axis=1) & np.all(self.boxes[:, 2:] > 0, axis=1))


class _FrameFiles:
    """Frames of a sequence directory, one per GT row, decoded on first use and then kept.

    Training revisits every frame many times; decoding a JPEG costs more than the crop.
    """

    def __init__(self, paths):
        self.paths = list(paths)
        self._decoded: dict[int, np.ndarray] = {}

    def __getitem__(self, row: int) -> np.ndarray:
        import cv2

        if row not in self._decoded:
            image = cv2.imread(str(self.paths[row]), cv2.IMREAD_COLOR)
            if image is None:
                raise SequenceError(f"{self.paths[row]}: unreadable image")
            self._decoded[row] = image
        return self._decoded[row]


def uses_frames(config: ExperimentConfig) -> bool:
    """Whether pairs read frames: for edge initialisation, a frames network or template, or distillation."""
    return (config.train.pairs.edge_init or config.model.representation == "frames"
            or config.model.template_input == "frames" or config.train.distill_from is not None)


def derive_seed(*words: int) -> int:
    """A 63-bit seed from integers, stable across processes and platforms."""
    return int(np.random.SeedSequence([int(w) for w in words]).generate_state(2, np.uint64)[0] >> np.uint64(1))


class GeneratorSource:
    """Procedural scenes: scene ``k`` of epoch ``e`` is ``generate_scene(config, derive_seed(seed, e, k))``."""

    def __init__(self, config: ExperimentConfig):
        from siamevent.scenes.generator import SceneConfig

        settings = config.train.scene
        needs_frames = uses_frames(config)
        # Every SceneSettings field that SceneConfig also has is passed on by name.
        scene_fields = {f.name for f in dataclasses.fields(SceneConfig)}
        shared = {f.name: getattr(settings, f.name) for f in dataclasses.fields(settings)
                  if f.name in scene_fields}
        self.scene_config = SceneConfig(**shared, keep_frames=needs_frames, blur_ns=())
        self.pairs_per_scene = settings.pairs_per_scene
        self.seed = config.train.seed
        self._cache: OrderedDict[int, Track] = OrderedDict()

    def track_for(self, epoch: int, index: int, rng: np.random.Generator) -> Track:
        key = derive_seed(self.seed, 1, epoch, index // self.pairs_per_scene)
        if key not in self._cache:
            from siamevent.scenes.generator import generate_scene

            scene = generate_scene(self.scene_config, key)
            self._cache[key] = Track(f"scene-{key}", scene.events, scene.boxes, scene.timestamps_us, scene.frames,
                                     procedural=True)
            while len(self._cache) > SCENE_CACHE_SIZE:
                self._cache.popitem(last=False)
        return self._cache[key]


class DatasetSource:
    """Sequence directories on disk (``Dataset(dir, split)``); pair ``i`` draws its sequence at random.

    Each sequence is read once, on its first pair, and then held in memory (events,
    boxes, decoded frames): pairs draw sequences at random, so any smaller cache
    would reload a whole ``events.h5`` for most pairs.
    """

    def __init__(self, config: ExperimentConfig, data_dir, split: str | None = None):
        from siamevent.data.sequence import Dataset

        self.dataset = Dataset(data_dir, split=split)
        self.needs_frames = uses_frames(config)
        self.model_takes_frames = config.model.representation == "frames"
        self.strict_frames = self.model_takes_frames or config.train.distill_from is not None
        self._tracks: dict[int, Track] = {}
        self._frames: dict[tuple, _FrameFiles] = {}

    def track_for(self, epoch: int, index: int, rng: np.random.Generator) -> Track:
        return self.track(int(rng.integers(len(self.dataset))))

    def other_track(self, track: Track, rng: np.random.Generator) -> Track | None:
        """A sequence of the dataset other than ``track``'s, drawn at random; None when there is none."""
        others = [key for key, path in enumerate(self.dataset.sequence_dirs) if path.name != track.name]
        return self.track(others[int(rng.integers(len(others)))]) if others else None

    def _frame_files(self, sequence) -> _FrameFiles:
        """Decoded frames, shared by sequences simulated from one video with other simulator settings
        (experiments/combine_datasets.py): their frames are the same images, held once."""
        source = sequence.meta.get("source")
        origin = (source.get("frames_dir") or source.get("path")) if isinstance(source, dict) else None
        key = ((os.path.realpath(origin), sequence.width, sequence.height, len(sequence.groundtruth))
               if isinstance(origin, str) else (str(sequence.path),))
        if key not in self._frames:
            self._frames[key] = _FrameFiles(sequence.frame_paths())
        return self._frames[key]

    def track(self, key: int) -> Track:
        """Sequence ``key`` of the dataset, read on first use."""
        if key not in self._tracks:
            sequence = self.dataset[key]
            frames = None
            if self.needs_frames and (sequence.has_frames or self.strict_frames):
                frames = self._frame_files(sequence)
            events = None if self.model_takes_frames else sequence.events()
            self._tracks[key] = Track(sequence.path.name, events, sequence.groundtruth,
                                      sequence.timestamps_us, frames)
        return self._tracks[key]


class MixedSource:
    """Each pair from procedural scenes with probability ``procedural_fraction``, else from the dataset.

    The draw uses the pair's own generator, so the mix is as deterministic as either source.
    """

    def __init__(self, config: ExperimentConfig):
        self.real = DatasetSource(config, config.train.data_dir, config.train.data_split)
        self.generator = GeneratorSource(config)
        self.procedural_fraction = config.train.procedural_fraction

    def track_for(self, epoch: int, index: int, rng: np.random.Generator) -> Track:
        source = self.generator if rng.random() < self.procedural_fraction else self.real
        return source.track_for(epoch, index, rng)

    def other_track(self, track: Track, rng: np.random.Generator) -> Track | None:
        return self.real.other_track(track, rng)


def make_source(config: ExperimentConfig):
    if config.train.source == "dataset":
        if config.train.procedural_fraction > 0:
            return MixedSource(config)
        return DatasetSource(config, config.train.data_dir, config.train.data_split)
    return GeneratorSource(config)


class PairSampler:
    """``pair(epoch, index) -> TrainingPair``, a pure function of ``(config.train.seed, epoch, index)``."""

    def __init__(self, config: ExperimentConfig, source=None):
        self.config = config
        self.pairs = config.train.pairs
        self.model = config.model
        self.source = source if source is not None else make_source(config)
        self._edge_cache: OrderedDict[tuple[str, int], EventStream] = OrderedDict()
        self.distill = config.train.distill_from is not None and config.model.representation != "frames"
        #: the template is the frame's crop (ModelConfig.template_input), the search events
        self.frames_template = config.model.template_input == "frames"
        self.precompute_edges = (self.pairs.precompute_edge_init and self.pairs.edge_init
                                 and config.model.representation != "frames" and not self.frames_template)
        self._warmed: set[str] = set()

    def pair(self, epoch: int, index: int) -> TrainingPair:
        rng = np.random.default_rng(derive_seed(self.config.train.seed, 0, epoch, index))
        track = self.source.track_for(epoch, index, rng)
        rows = track.valid_rows
        if self.precompute_edges and not track.procedural and track.name not in self._warmed:
            self.precompute_edge_init(track)
        if len(rows) < 2:
            raise SequenceError(f"{track.name}: fewer than two GT rows with a valid box; cannot draw pairs")
        last = None
        for _ in range(MAX_ATTEMPTS):
            search_us = self._search_window_us(rng)
            rows_pair = self._rows(track, rows, search_us, rng)
            if rows_pair is None:
                continue
            last = self._build(track, *rows_pair, search_us, rng)
            if self._enough_events(last):
                return self._augment(last, rng)
        if last is None:
            raise SequenceError(
                f"{track.name}: no two valid GT rows are within max_gap_us={self.pairs.max_gap_us} us "
                f"with search_window_us={self.pairs.search_window_us} and "
                f"max_overlap_us={self.pairs.max_overlap_us}; raise max_gap_us or max_overlap_us"
            )
        return last

    # ------------------------------------------------------------ internals
    def _search_window_us(self, rng: np.random.Generator) -> int:
        if self.pairs.search_window_range_us is None:
            return self.pairs.search_window_us
        low, high = self.pairs.search_window_range_us
        return int(round(np.exp(rng.uniform(np.log(low), np.log(high)))))

    def _rows(self, track: Track, rows: np.ndarray, search_us: int,
              rng: np.random.Generator) -> tuple[int, int] | None:
        ts = track.timestamps_us
        template_row = int(rows[rng.integers(len(rows))])
        t2 = int(ts[template_row])
        gap = ts[rows] - t2
        if self.pairs.search_window_gt_interval:
            search_start = ts[np.maximum(rows - 1, 0)]
        else:
            search_start = ts[rows] - search_us
        allowed = rows[(gap > 0) & (gap <= self.pairs.max_gap_us)
                       & (search_start >= t2 - self.pairs.max_overlap_us)]
        if not len(allowed):
            return None
        return template_row, int(allowed[rng.integers(len(allowed))])

    def _augmented_region(self, track: Track, box, out_size: int, search: bool, rng: np.random.Generator):
        x, y, w, h = (float(v) for v in box)
        min_side = self._min_region_side(track)
        if search:
            rw, rh = search_region_size(w, h, self.model.exemplar_size, self.model.instance_size, min_side)
        else:
            rw, rh = target_region_size(w, h, min_side)
        stretch = self.pairs.max_stretch
        rw *= 1.0 + rng.uniform(-stretch, stretch)
        rh *= 1.0 + rng.uniform(-stretch, stretch)
        shift = rng.uniform(-self.pairs.max_shift_px, self.pairs.max_shift_px, size=2)
        cx = x + w / 2.0 + shift[0] * rw / out_size
        cy = y + h / 2.0 + shift[1] * rh / out_size
        return cx, cy, rw, rh

    def _min_region_side(self, track: Track) -> float:
        """``ModelConfig.min_region_frac`` of ``track``'s sensor, in pixels."""
        return self.model.min_region_frac * track.longer_side if self.model.min_region_frac > 0 else 0.0

    def _build(self, track: Track, template_row: int, search_row: int, search_us: int, rng) -> TrainingPair:
        exemplar, instance = self.model.exemplar_size, self.model.instance_size
        z_region = self._augmented_region(track, track.boxes[template_row], exemplar, False, rng)
        search_box, size_log_change = track.boxes[search_row], (0.0, 0.0)
        if self.pairs.size_jitter > 0:  # drawn only when on, so other runs draw the same pairs
            search_box, size_log_change = _mis_sized(search_box, self.pairs.size_jitter, rng)
        if self.model.min_region_frac > 0:
            size_log_change = _floored_size_log_change(size_log_change, track.boxes[template_row], search_box,
                                                       self._min_region_side(track))
        x_region = self._augmented_region(track, search_box, instance, True, rng)
        negative, searched = False, track
        if self.pairs.negative_fraction > 0 and rng.random() < self.pairs.negative_fraction:
            if self.pairs.negative_source == "other_target":
                foreign = self._other_target(track, rng)
                if foreign is not None:
                    searched, search_row = foreign
                    x_region = self._augmented_region(searched, searched.boxes[search_row], instance, True, rng)
                    negative = True
            else:
                away = _region_without(track.boxes[search_row], x_region, track.events.width,
                                       track.events.height, rng)
                if away is not None:
                    x_region, negative = away, True
        t2, t4 = int(track.timestamps_us[template_row]), int(searched.timestamps_us[search_row])
        z_window = (t2 - self.pairs.template_window_us, t2)
        if self.pairs.search_window_gt_interval:
            # The tracker's update at row k sees (t_{k-1}, t_k] and normalises time over it.
            x_window = (int(searched.timestamps_us[search_row - 1]), t4)
            search_from = x_window[0] + 1
        else:
            x_window = (t4 - search_us, t4)
            search_from = x_window[0]
        if self.model.representation == "frames":
            template = _image_crop(track.frame(template_row), z_region, exemplar)
            search = _image_crop(searched.frame(search_row), x_region, instance)
        else:
            # The coin is drawn only when the option is on, so runs without it draw the same pairs.
            edge_init = self.pairs.edge_init and not (
                self.pairs.event_template_fraction > 0 and rng.random() < self.pairs.event_template_fraction)
            frame = track.frame(template_row) if edge_init or self.frames_template else None
            if self.frames_template:
                template = _image_crop(frame, z_region, exemplar)
            elif frame is not None:
                edges = self._edge_events(track, template_row, frame, t2)
                template = crop_region_events(edges, *z_region, exemplar)
            else:
                template = crop_region_events(track.events, *z_region, exemplar, t0=z_window[0], t1=t2)
            search = crop_region_events(searched.events, *x_region, instance, t0=search_from, t1=t4)
            search, x_window = self._reach_back(searched, search, x_region, x_window)
            search, x_window = self._cap_density(search, x_window)
            if self.pairs.motion_compensation:
                search = compensate_motion(search, x_window[1])
            if self.distill:
                return TrainingPair(template, search, z_window, x_window, track.name,
                                    template_image=_image_crop(track.frame(template_row), z_region, exemplar),
                                    search_image=_image_crop(searched.frame(search_row), x_region, instance),
                                    negative=negative, size_log_change=size_log_change)
        return TrainingPair(template, search, z_window, x_window, track.name, negative=negative,
                            size_log_change=size_log_change)

    def _other_target(self, track: Track, rng: np.random.Generator) -> tuple[Track, int] | None:
        """Another sequence and one of its GT rows with a valid box and interval before it, or None."""
        other = self.source.other_track(track, rng)
        if other is None:
            return None
        rows = other.valid_rows[other.valid_rows >= 1]
        return (other, int(rows[rng.integers(len(rows))])) if len(rows) else None

    def precompute_edge_init(self, track: Track) -> None:
        """Simulate the edge initialisation of every valid row of ``track`` now (``precompute_edge_init``)."""
        self._warmed.add(track.name)
        if track.frames is None:
            return
        for row in track.valid_rows:
            self._edge_events(track, int(row), track.frame(int(row)), int(track.timestamps_us[row]))

    def _edge_events(self, track: Track, row: int, frame: np.ndarray, t_us: int) -> EventStream:
        """The edge initialisation of GT row ``row``, over every region augmentation can draw.

        It depends only on the frame, the box and the window, so it is simulated once per
        row and kept (at most ``EDGE_CACHE_SIZE`` rows): augmentation only moves the crop.
        """
        key = (track.name, row)
        cached = self._edge_cache.get(key)
        if cached is None:
            box = track.boxes[row]
            x, y, w, h = (float(v) for v in box)
            rw, rh = target_region_size(w, h, self._min_region_side(track))
            # The largest stretch, plus the largest shift in sensor pixels, on each side.
            grow = (1.0 + self.pairs.max_stretch) * (1.0 + 2.0 * self.pairs.max_shift_px / self.model.exemplar_size)
            region = (x + w / 2.0, y + h / 2.0, rw * grow + 2.0, rh * grow + 2.0)
            cached = _edge_init_events(frame, box, t_us, self.pairs.template_window_us, region,
                                       self.model.exemplar_size, self.pairs.edge_init_min_shift_px)
            self._edge_cache[key] = cached
            while len(self._edge_cache) > EDGE_CACHE_SIZE:
                self._edge_cache.popitem(last=False)
        return cached

    def _reach_back(self, track: Track, search: RegionEvents, x_region, window: tuple[int, int]):
        """The tracker's ``search_reach_us``: a search crop under the density cap in its own
        window takes the events of ``(t4 - search_reach_us, t4]`` instead."""
        reach_from = window[1] - self.pairs.search_reach_us
        if not self.pairs.search_reach_us or reach_from >= window[0] or self._over_cap(search):
            return search, window
        longer = crop_region_events(track.events, *x_region, self.model.instance_size,
                                    t0=reach_from + 1, t1=window[1])
        return longer, (reach_from, window[1])

    def _over_cap(self, search: RegionEvents) -> bool:
        return len(search) > 0 and density_cut(search.x + search.origin_x, search.y + search.origin_y,
                                               *search.region, self.pairs.max_search_density) > 0

    def _cap_density(self, search: RegionEvents, window: tuple[int, int]):
        """The tracker's density cap (``TrackerConfig.max_search_density``) on a search crop."""
        cap = self.pairs.max_search_density
        if cap <= 0 or len(search) == 0:
            return search, window
        start = density_cut(search.x + search.origin_x, search.y + search.origin_y, *search.region, cap)
        if start == 0:
            return search, window
        kept = dataclasses.replace(search, x=search.x[start:], y=search.y[start:],
                                   t=search.t[start:], p=search.p[start:])
        return kept, (max(int(kept.t[0]) - 1, window[0]), window[1])

    def _augment(self, pair: TrainingPair, rng: np.random.Generator) -> TrainingPair:
        """Search-event dropout, the flips and time reversal; drawn after everything else, and
        each only when on, so that without them every pair is what it was before they existed."""
        dropout = self.pairs.search_event_dropout
        if dropout > 0 and isinstance(pair.search, RegionEvents) and len(pair.search):
            kept = rng.random(len(pair.search)) >= rng.uniform(0.0, dropout)
            search = pair.search
            pair = dataclasses.replace(pair, search=dataclasses.replace(
                search, x=search.x[kept], y=search.y[kept], t=search.t[kept], p=search.p[kept]))
        if self.pairs.flip_prob > 0 and rng.random() < self.pairs.flip_prob:
            pair = dataclasses.replace(pair, flip=True)
        if self.pairs.vflip_prob > 0 and rng.random() < self.pairs.vflip_prob:
            pair = dataclasses.replace(pair, flip_vertical=True)
        if self.pairs.time_reversal_prob > 0 and rng.random() < self.pairs.time_reversal_prob:
            pair = dataclasses.replace(pair, template=_time_reversed(pair.template, pair.template_window),
                                       search=_time_reversed(pair.search, pair.search_window))
        return pair

    def _enough_events(self, pair: TrainingPair) -> bool:
        regions = [crop for crop in (pair.template, pair.search) if isinstance(crop, RegionEvents)]
        return all(len(crop) >= self.pairs.min_events for crop in regions)


def _time_reversed(crop, window: tuple[int, int]):
    """The events of ``crop`` (a ``RegionEvents``; a frame crop is returned as it is) as the video
    played backwards makes them: polarity inverted, time mirrored within ``[t0, t1]``, order
    reversed so that time still rises."""
    if not isinstance(crop, RegionEvents):
        return crop
    t0, t1 = window
    return dataclasses.replace(crop, x=crop.x[::-1].copy(), y=crop.y[::-1].copy(),
                               t=(t0 + t1 - crop.t[::-1]).astype(crop.t.dtype),
                               p=(1 - crop.p[::-1]).astype(crop.p.dtype))


def _mis_sized(box, jitter: float, rng: np.random.Generator):
    """``box`` with its size wrong by a drawn log error (same centre), and the log change that undoes it."""
    common = rng.uniform(-jitter, jitter)
    aspect = rng.uniform(-jitter / 3.0, jitter / 3.0)
    x, y, w, h = (float(v) for v in box)
    cw, ch = w * math.exp(common + aspect), h * math.exp(common - aspect)
    return (x + (w - cw) / 2.0, y + (h - ch) / 2.0, cw, ch), (-(common + aspect), -(common - aspect))


def _floored_size_log_change(size_log_change, template_box, search_box, min_side: float):
    """The scale head's label when regions are floored at ``min_side``.

    The head reads the target's size in the search crop against its size in the template crop.
    Without a floor both crops scale with their box, so that ratio is the search box's size
    error. A floored region does not grow with its box, so the label gains the log factor the
    floor enlarged the search region by and loses the template's; the tracker adds the same
    difference back (``SiameseLocator.locate``'s ``search_floor_log``).
    """
    offset = region_floor_log(*template_box[2:4], min_side) - region_floor_log(*search_box[2:4], min_side)
    return size_log_change[0] + offset, size_log_change[1] + offset


#: draws of a negative pair's search centre before the pair stays positive
NEGATIVE_DRAWS = 20


def _region_without(box, region, width: int, height: int, rng: np.random.Generator):
    """``region``'s size centred on the sensor where it does not overlap ``box``, or None."""
    x, y, w, h = (float(v) for v in box)
    _, _, rw, rh = region
    for _ in range(NEGATIVE_DRAWS):
        cx, cy = rng.uniform(0.0, width), rng.uniform(0.0, height)
        if abs(cx - (x + w / 2.0)) > (rw + w) / 2.0 or abs(cy - (y + h / 2.0)) > (rh + h) / 2.0:
            return cx, cy, rw, rh
    return None


def _image_crop(frame: np.ndarray | None, region, out_size: int) -> np.ndarray:
    if frame is None:
        raise SequenceError("representation='frames' needs frames: a generated scene or a sequence with frames/")
    crop = crop_image(frame, *region, out_size)
    return np.ascontiguousarray(np.moveaxis(crop, -1, 0), dtype=np.float32)


def _edge_init_events(frame: np.ndarray, box, t_us: int, duration_us: int, region, out_size: int,
                      min_shift_px: float = 0.0) -> EventStream:
    """Target edge initialisation (paper Sec. 3.4) simulated on the region's part of the frame only.

    A margin of twice the virtual camera's sweep keeps the sub-image's own borders
    from firing inside the region. The events come back in sensor coordinates.
    """
    from siamevent.simulator import target_edge_events
    from siamevent.simulator.edge_init import sweep_length

    height, width = frame.shape[:2]
    ox, oy, gw, gh = region_grid(*region, out_size, width, height)
    margin = 4 + math.ceil(2.0 * sweep_length(box[2], box[3], min_shift_px=min_shift_px))
    x0, y0 = max(ox - margin, 0), max(oy - margin, 0)
    x1, y1 = min(ox + gw + margin, width), min(oy + gh + margin, height)
    local = target_edge_events(frame[y0:y1, x0:x1], box, t_us, duration_us=duration_us,
                               min_shift_px=min_shift_px)
    events = local.events.copy()
    events["x"] += x0
    events["y"] += y0
    return EventStream(events, width, height)


def collate_pairs(pairs: list[TrainingPair]) -> dict:
    """A batch: per branch, a list of regions (events) or a stacked ``(B, 3, S, S)`` tensor (frames)."""
    import torch

    batch = {
        "template_windows": [p.template_window for p in pairs],
        "search_windows": [p.search_window for p in pairs],
        "sequences": [p.sequence for p in pairs],
        "flips": [p.flip for p in pairs],
        "vertical_flips": [p.flip_vertical for p in pairs],
        "negatives": [p.negative for p in pairs],
        "size_log_changes": torch.tensor([p.size_log_change for p in pairs], dtype=torch.float32),
    }
    for key in ("template", "search"):
        crops = [getattr(p, key) for p in pairs]
        batch[key] = torch.from_numpy(np.stack(crops)) if isinstance(crops[0], np.ndarray) else crops
    if pairs[0].template_image is not None:
        batch["template_image"] = torch.from_numpy(np.stack([p.template_image for p in pairs]))
        batch["search_image"] = torch.from_numpy(np.stack([p.search_image for p in pairs]))
    return batch


class PairDataset:
    """A map-style dataset for ``torch.utils.data.DataLoader``: item ``i`` of the current epoch."""

    def __init__(self, config: ExperimentConfig, source=None):
        self.sampler = PairSampler(config, source)
        self.epoch = 0
        self.size = config.train.epoch_size

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, item):
        # The DataLoader's batch sampler passes (epoch, index) so workers never depend on set_epoch timing.
        epoch, index = item if isinstance(item, tuple) else (self.epoch, item)
        return self.sampler.pair(epoch, index)
