"""Every tracker the evaluation knows, by the name used on the CLI and in result folders."""

from __future__ import annotations

from collections.abc import Callable

from siamevent.errors import SiamEventError
from siamevent.tracking.base import Tracker


def _siamevent(**options) -> Tracker:
    from siamevent.tracking.siamevent_tracker import SiamEventTracker

    config = options.pop("config", "fast")
    weights = options.pop("weights", None)
    tracker = SiamEventTracker.from_pretrained(config=config, weights=weights, **options)
    tracker.name = "siamevent"
    return tracker


def _siamfc(input_kind: str, name: str) -> Callable[..., Tracker]:
    def build(**options) -> Tracker:
        from siamevent.baselines.siamfc_frames import SiamFCFrameTracker

        return SiamFCFrameTracker(input_kind=input_kind, name=name, **options)

    return build


def _mitrokhin(**options) -> Tracker:
    from siamevent.baselines.mitrokhin import MitrokhinTracker

    return MitrokhinTracker(**options)


def _event_frames(algorithm: str) -> Callable[..., Tracker]:
    def build(**options) -> Tracker:
        from siamevent.baselines.event_frames import EventFrameTracker

        return EventFrameTracker(algorithm=algorithm, name=algorithm, **options)

    return build


def _opencv_frames(algorithm: str) -> Callable[..., Tracker]:
    def build(**options) -> Tracker:
        from siamevent.baselines.opencv_trackers import OpenCVFrameTracker

        return OpenCVFrameTracker(algorithm=algorithm, input_kind="frames", name=f"{algorithm}-frames", **options)

    return build


_BUILDERS: dict[str, Callable[..., Tracker]] = {
    "siamevent": _siamevent,
    "siamfc": _siamfc("frames", "siamfc"),
    "siamfc-blur8": _siamfc("blur_8", "siamfc-blur8"),
    "siamfc-blur16": _siamfc("blur_16", "siamfc-blur16"),
    "mitrokhin": _mitrokhin,
    "csrt": _event_frames("csrt"),
    "kcf": _event_frames("kcf"),
    "csrt-frames": _opencv_frames("csrt"),
    "kcf-frames": _opencv_frames("kcf"),
}

TRACKER_NAMES: tuple[str, ...] = tuple(_BUILDERS)

#: what each tracker reads from a sequence directory, so a dataset without frames can say so up front
TRACKER_INPUTS: dict[str, str] = {
    "siamevent": "events", "siamfc": "frames", "siamfc-blur8": "blur_8", "siamfc-blur16": "blur_16",
    "mitrokhin": "events", "csrt": "events", "kcf": "events", "csrt-frames": "frames", "kcf-frames": "frames",
}


def parse_tracker_names(text: str) -> list[str]:
    """``"a,b"`` -> ``["a", "b"]``, rejecting unknown names with the list of known ones."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise SiamEventError(f"--trackers: no tracker named; choose from {list(TRACKER_NAMES)}")
    unknown = [n for n in names if n not in _BUILDERS]
    if unknown:
        raise SiamEventError(f"--trackers: unknown tracker(s) {unknown}; choose from {list(TRACKER_NAMES)}")
    return list(dict.fromkeys(names))


def make_tracker(name: str, **options) -> Tracker:
    """A fresh tracker ``name`` with ``options`` passed to its constructor."""
    if name not in _BUILDERS:
        raise SiamEventError(f"unknown tracker {name!r}; choose from {list(TRACKER_NAMES)}")
    return _BUILDERS[name](**options)
