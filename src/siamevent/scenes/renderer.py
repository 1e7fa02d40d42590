"""Render a :class:`ScenePlan` frame by frame through the event simulator.

Per render frame: background view (a sub-pixel warp of the canvas when the camera
moves), sprites composited back to front, global gain with saturation at 255,
then the simulator. At GT frames it also keeps the frame, the N-merged blur of
the last N render frames, the target's mask and its visible fraction.
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numba
import numpy as np

from siamevent.scenes.plan import ScenePlan
from siamevent.scenes.sprites import composite
from siamevent.events.container import EVENT_DTYPE, EventStream
from siamevent.simulator import EventSimulator, SimulatorConfig

MASK_THRESHOLD = 0.5


@dataclass(eq=False)
class RenderOutput:
    events: EventStream
    boxes: np.ndarray
    timestamps_us: np.ndarray
    frames: list[np.ndarray] | None
    blurred: dict[int, list[np.ndarray]]
    masks: np.ndarray
    visible_fraction: np.ndarray
    in_view: np.ndarray
    first_frame: np.ndarray


def gt_box(box: tuple[float, float, float, float], mask: np.ndarray) -> np.ndarray:
    """The GT row for the target's full (unclipped) ``box`` and its in-view ``mask``.

    Inside the sensor the sub-pixel box is exact. Partly outside, the visible part's
    extent depends on the shape, so the row is the bounding box of the in-view mask
    (whole pixels). Nothing in view gives a NaN row.
    """
    height, width = mask.shape
    if _inside(box, width, height):
        return np.array(box, np.float64)
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return np.full(4, np.nan)
    return np.array([cols[0], rows[0], cols[-1] + 1 - cols[0], rows[-1] + 1 - rows[0]], np.float64)


@contextlib.contextmanager
def library_threads(count: int) -> Iterator[None]:
    """Cap numba's and OpenCV's worker threads for the block (``count <= 0`` leaves them alone).

    Per-frame work at sensor sizes like 240 x 180 is about a millisecond, too little
    to split across threads with profit; data-loader workers, one thread each, use
    the cores instead (timings in docs/generator.md).
    """
    if count <= 0:
        yield
        return
    numba_before, cv2_before = numba.get_num_threads(), cv2.getNumThreads()
    numba.set_num_threads(min(count, numba.config.NUMBA_NUM_THREADS))
    cv2.setNumThreads(count)
    try:
        yield
    finally:
        numba.set_num_threads(numba_before)
        cv2.setNumThreads(cv2_before)


def render_plan(plan: ScenePlan, simulator_config: SimulatorConfig, blur_ns: tuple[int, ...],
                keep_frames: bool, threads: int = 1) -> RenderOutput:
    with library_threads(threads):
        return _render(plan, simulator_config, blur_ns, keep_frames)


def _render(plan: ScenePlan, simulator_config: SimulatorConfig, blur_ns: tuple[int, ...],
            keep_frames: bool) -> RenderOutput:
    width, height = plan.width, plan.height
    simulator = EventSimulator(width, height, simulator_config)
    is_gt = np.zeros(len(plan.times_us), bool)
    is_gt[plan.gt_indices] = True
    recent: deque[np.ndarray] = deque(maxlen=max(blur_ns, default=1))
    static_view = None if plan.camera_moves else _view(plan.canvas, plan.camera[0], width, height)

    chunks: list[np.ndarray] = []
    boxes, frames, masks, visible, in_view = [], [], [], [], []
    blurred: dict[int, list[np.ndarray]] = {int(n): [] for n in blur_ns}
    first_frame = None
    for index, t_us in enumerate(plan.times_us):
        if static_view is not None:
            frame = static_view.copy()
        else:
            frame = _view(plan.canvas, plan.camera[index], width, height)
        target_placed = occluder_placed = None
        for layer_index, layer in enumerate(plan.layers):
            placed = composite(frame, layer.sprite, *layer.origin(index))
            if layer_index == plan.target_index:
                target_placed = placed
            elif layer_index == plan.occluder_index:
                occluder_placed = placed
        gain = plan.gain[index]
        if gain != 1.0:
            frame *= gain
            np.minimum(frame, 255.0, out=frame)
        if index >= plan.first_index:
            gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            chunk = simulator.feed(gray, int(t_us)).events
            if len(chunk):
                chunks.append(chunk)
        recent.append(frame)
        if not is_gt[index]:
            continue
        image = _to_uint8(frame)
        if first_frame is None:
            first_frame = image
        if keep_frames:
            frames.append(image)
        if blurred:
            # One stack for all N: the pixel-wise mean of the last N render frames.
            stack = np.stack(recent)
            for n in blurred:
                blurred[n].append(_to_uint8(stack[-n:].mean(axis=0, dtype=np.float32)))
        full_target = _full_alpha(target_placed, width, height)
        full_occluder = _full_alpha(occluder_placed, width, height)
        total = float(full_target.sum())
        visible.append(float((full_target * (1.0 - full_occluder)).sum()) / total if total > 0 else 0.0)
        mask = full_target >= MASK_THRESHOLD
        masks.append(mask)
        full_box = plan.target.box(index)
        boxes.append(gt_box(full_box, mask))
        in_view.append(_inside(full_box, width, height))

    events = np.concatenate(chunks) if chunks else np.zeros(0, EVENT_DTYPE)
    return RenderOutput(
        events=EventStream(events, width, height),
        boxes=np.stack(boxes),
        timestamps_us=plan.times_us[plan.gt_indices].astype(np.int64),
        frames=frames if keep_frames else None,
        blurred=blurred,
        masks=np.stack(masks),
        visible_fraction=np.array(visible),
        in_view=np.array(in_view, bool),
        first_frame=first_frame,
    )


def _inside(box, width: int, height: int) -> bool:
    x, y, w, h = box
    return x >= 0 and y >= 0 and x + w <= width and y + h <= height


def _view(canvas: np.ndarray, offset: np.ndarray, width: int, height: int) -> np.ndarray:
    """The ``width`` x ``height`` window of ``canvas`` whose top-left corner is at sub-pixel ``offset``.

    ``getRectSubPix`` is a bilinear translation, ~7x faster than ``warpAffine`` here.
    """
    centre = (float(offset[0]) + (width - 1) / 2.0, float(offset[1]) + (height - 1) / 2.0)
    return cv2.getRectSubPix(canvas, (width, height), centre)


def _full_alpha(placed, width: int, height: int) -> np.ndarray:
    out = np.zeros((height, width), np.float32)
    if placed is not None:
        rgba, x0, y0 = placed
        out[y0:y0 + rgba.shape[0], x0:x0 + rgba.shape[1]] = rgba[:, :, 3]
    return out


def _to_uint8(frame: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(frame), 0, 255).astype(np.uint8)
