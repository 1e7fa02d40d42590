"""Every tracker the evaluation knows, by the name used on the CLI and in result folders.

Besides the built-in names, a tracker from outside the package runs by name:

* ``module:Class`` (e.g. ``mypkg.mytracker:MyTracker``): ``Class`` in the importable
  ``module``, a subclass of :class:`~siamevent.tracking.base.Tracker` built with no
  arguments; the name as written is its name in results and result folders;
* a name registered in the ``siamevent.trackers`` entry-point group by an installed
  package (``[project.entry-points."siamevent.trackers"] mytracker = "mypkg.mytracker:MyTracker"``).

The evaluation's worker processes resolve the name again, so the module must be
importable there too (installed, or on ``PYTHONPATH``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib.metadata import entry_points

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


ENTRY_POINT_GROUP = "siamevent.trackers"


def _plugin_names() -> dict:
    return {point.name: point for point in entry_points(group=ENTRY_POINT_GROUP)}


def _known() -> str:
    plugins = sorted(set(_plugin_names()) - set(_BUILDERS))
    return f"choose from {list(TRACKER_NAMES) + plugins}, or name your own Tracker class as module:Class"


def tracker_class(name: str) -> type[Tracker]:
    """The class of the outside tracker ``name`` (``module:Class`` or an entry point), checked."""
    point = _plugin_names().get(name)
    target = point.value if point is not None else name
    module_name, _, class_name = target.partition(":")
    if not module_name or not class_name:
        raise SiamEventError(f"unknown tracker {name!r}; {_known()}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise SiamEventError(f"tracker {name!r}: cannot import module {module_name!r} ({exc}); install it or put "
                             "its folder on PYTHONPATH") from exc
    except Exception as exc:  # noqa: BLE001 - the user's module failed while importing: say so in one line
        raise SiamEventError(f"tracker {name!r}: importing module {module_name!r} failed: "
                             f"{type(exc).__name__}: {exc}") from exc
    cls = getattr(module, class_name, None)
    if cls is None:
        raise SiamEventError(f"tracker {name!r}: module {module_name!r} has no {class_name!r}")
    if not (isinstance(cls, type) and issubclass(cls, Tracker)):
        raise SiamEventError(f"tracker {name!r}: {target} is not a Tracker; subclass "
                             "siamevent.tracking.base.Tracker (or EventTracker / FrameTracker)")
    return cls


def parse_tracker_names(text: str) -> list[str]:
    """``"a,b"`` -> ``["a", "b"]``, rejecting unknown names with the list of known ones.

    Outside trackers (``module:Class``, entry points) are imported here, so a missing
    module or class fails before any tracking.
    """
    names = list(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        raise SiamEventError(f"--trackers: no tracker named; {_known()}")
    unknown = [n for n in names if n not in _BUILDERS and ":" not in n and n not in _plugin_names()]
    if unknown:
        raise SiamEventError(f"--trackers: unknown tracker(s) {unknown}; {_known()}")
    for name in names:
        if name not in _BUILDERS:
            tracker_class(name)
    return names


def make_tracker(name: str, **options) -> Tracker:
    """A fresh tracker ``name`` with ``options`` passed to its constructor."""
    if name in _BUILDERS:
        return _BUILDERS[name](**options)
    tracker = tracker_class(name)(**options)
    if tracker.name == Tracker.name:
        tracker.name = name
    return tracker
