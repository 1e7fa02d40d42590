"""OpenCV's CSRT and KCF trackers behind the :class:`~siamevent.tracking.base.FrameTracker` interface.

OpenCV 4.5.1+ and 5.x expose them at the top level (``cv2.TrackerCSRT_create``);
older contrib builds only under ``cv2.legacy``. Both are looked up here so the
rest of siamevent never touches the difference.
"""

from __future__ import annotations

import numpy as np

from siamevent.errors import TrackingError
from siamevent.geometry import check_box, clamp_box
from siamevent.tracking.base import FrameTracker, TrackedBox

OPENCV_ALGORITHMS = ("csrt", "kcf")


def create_opencv_tracker(algorithm: str):
    """A fresh OpenCV tracker object for ``csrt`` or ``kcf``."""
    import cv2

    factory_name = {"csrt": "TrackerCSRT_create", "kcf": "TrackerKCF_create"}.get(algorithm)
    if factory_name is None:
        raise TrackingError(f"unknown OpenCV tracker {algorithm!r}; choose one of {list(OPENCV_ALGORITHMS)}")
    for namespace in (cv2, getattr(cv2, "legacy", None)):
        factory = getattr(namespace, factory_name, None)
        if factory is not None:
            return factory()
    raise TrackingError(
        f"the {algorithm} tracker needs OpenCV's contrib modules, which this cv2 ({cv2.__version__}) lacks: "
        "pip uninstall opencv-python opencv-python-headless && pip install opencv-contrib-python-headless"
    )


def integer_rect(box, width: int, height: int) -> tuple[int, int, int, int]:
    """OpenCV wants an integer rect inside the image; round outward so the target stays covered."""
    x, y, w, h = clamp_box(check_box(box), width, height, min_size=2.0)
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    x1, y1 = int(np.ceil(x + w)), int(np.ceil(y + h))
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, width), min(y1, height)
    return x0, y0, max(x1 - x0, 1), max(y1 - y0, 1)


class OpenCVImageTracker:
    """Wraps one OpenCV tracker; keeps the last box when OpenCV reports a loss."""

    def __init__(self, algorithm: str):
        self.algorithm = algorithm
        self._tracker = None
        self.box: tuple[float, float, float, float] | None = None

    def init(self, image: np.ndarray, box) -> None:
        height, width = image.shape[:2]
        self._tracker = create_opencv_tracker(self.algorithm)
        self._tracker.init(image, integer_rect(box, width, height))
        self.box = check_box(box)

    def update(self, image: np.ndarray) -> TrackedBox:
        """The new box, or the last one reported ``lost`` when OpenCV says it lost the target
        (OpenCV gives no confidence: NaN)."""
        if self._tracker is None:
            raise TrackingError(f"{self.algorithm}: update() called before init()")
        ok, rect = self._tracker.update(image)
        found = bool(ok) and rect[2] > 0 and rect[3] > 0
        if found:
            self.box = tuple(float(v) for v in rect)
        return TrackedBox(self.box, float("nan"), "tracked" if found else "lost")


class OpenCVFrameTracker(FrameTracker):
    """CSRT / KCF on the sequence's images (``frames`` by default: the clean video)."""

    def __init__(self, algorithm: str = "csrt", input_kind: str = "frames", name: str | None = None):
        self.algorithm = algorithm
        self.input_kind = input_kind
        self.name = name or f"{algorithm}-{input_kind}"
        self._core = OpenCVImageTracker(algorithm)
        create_opencv_tracker(algorithm)  # fail at construction, not mid-sequence

    def init_frame(self, image: np.ndarray, box) -> None:
        self._core.init(image, box)

    def update_frame(self, image: np.ndarray) -> TrackedBox:
        return self._core.update(image)
