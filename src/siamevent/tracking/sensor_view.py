"""One still of the events around a time, in sensor coordinates: where a person reads off an init box.

The image shows the events of ``(t - window, t]`` in polarity colours, each sensor
pixel an integer ``zoom`` of image pixels, with axes labelled in sensor pixels
(0-based, x to the right, y down: the coordinates of ``--init x,y,w,h``) and a grid.
Pixel column ``i`` spans ``[i, i + 1)`` on the axis, so a box's corner sits on a grid line.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from siamevent.errors import SiamEventError
from siamevent.events import EventStream
from siamevent.io_utils import atomic_path

#: image types a still is written as (matplotlib writes them)
STILL_SUFFIXES = (".png", ".jpg", ".jpeg", ".pdf", ".svg")
#: pixels per inch of the still: with it, one sensor pixel is exactly ``zoom`` image pixels
DPI = 100


def window_at(stream: EventStream, t_us: int, window_us: int) -> EventStream:
    """The events of ``(t_us - window_us, t_us]``."""
    if window_us <= 0:
        raise SiamEventError(f"the window must be positive, got {window_us} us")
    return stream.slice_time_right_closed(int(t_us) - int(window_us), int(t_us))


def write_sensor_view(stream: EventStream, t_us: int, out_path: str | os.PathLike, *, window_us: int,
                      zoom: int, boxes=()) -> tuple[Path, int]:
    """Write the still of the events of ``(t_us - window_us, t_us]`` at ``zoom`` image pixels per
    sensor pixel, with sensor-coordinate axes and a grid, and ``boxes`` (x, y, w, h) outlined;
    returns the path and how many events it shows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    from matplotlib.ticker import MultipleLocator

    from siamevent.tracking.render import event_image

    out_path = Path(out_path)
    if zoom < 1:
        raise SiamEventError(f"--zoom must be a positive integer, got {zoom}")
    events = window_at(stream, t_us, window_us)
    image = event_image(events)[:, :, ::-1]
    width, height = stream.width, stream.height
    margin_left, margin_bottom, margin_top, margin_right = 0.7, 0.55, 0.45, 0.2  # inches, for labels
    figure = plt.figure(figsize=(width * zoom / DPI + margin_left + margin_right,
                                 height * zoom / DPI + margin_bottom + margin_top), dpi=DPI)
    fig_w, fig_h = figure.get_size_inches()
    axes = figure.add_axes((margin_left / fig_w, margin_bottom / fig_h,
                            width * zoom / DPI / fig_w, height * zoom / DPI / fig_h))
    axes.imshow(image, extent=(0, width, height, 0), interpolation="nearest")
    major = _grid_step(max(width, height))
    axes.xaxis.set_major_locator(MultipleLocator(major))
    axes.yaxis.set_major_locator(MultipleLocator(major))
    axes.grid(True, which="major", color="white", alpha=0.35, linewidth=0.6)
    if zoom >= 4:  # a line per sensor pixel only where a pixel is large enough to see between them
        axes.xaxis.set_minor_locator(MultipleLocator(1))
        axes.yaxis.set_minor_locator(MultipleLocator(1))
        axes.grid(True, which="minor", color="white", alpha=0.1, linewidth=0.3)
    axes.tick_params(labelsize=7)
    axes.set_xlabel("x (sensor pixels)", fontsize=8)
    axes.set_ylabel("y (sensor pixels)", fontsize=8)
    for box in boxes:
        x, y, w, h = (float(v) for v in box)
        axes.add_patch(Rectangle((x, y), w, h, fill=False, edgecolor="#50dc50", linewidth=1.2))
    since_first = f"{(int(t_us) - stream.t_first) / 1e6:.3f} s after the first event, " if len(stream) else ""
    # two lines, so that a small sensor's narrow figure does not cut the title off
    axes.set_title(f"{since_first}t = {int(t_us)} us\nthe events of the last {window_us / 1000:g} ms "
                   f"({len(events):,}); sensor {width}x{height}, zoom {zoom}x", fontsize=8)
    with atomic_path(out_path) as tmp:
        figure.savefig(tmp, dpi=DPI, format=out_path.suffix.lstrip(".").lower().replace("jpg", "jpeg"))
    plt.close(figure)
    return out_path, len(events)


def _grid_step(long_side: int) -> int:
    """A labelled grid line every 10 sensor pixels on small sensors, fewer on large ones."""
    for step in (10, 20, 50, 100):
        if long_side / step <= 30:
            return step
    return 200


def time_in_recording(stream: EventStream, at_s: float | None = None, at_us: int | None = None,
                      flag: str = "--at") -> int:
    """An absolute time in us from ``at_s`` seconds after the first event, or ``at_us`` as given."""
    if at_us is not None:
        return int(at_us)
    if not len(stream):
        raise SiamEventError(f"{flag}-s counts from the first event, and the input holds none")
    if at_s is None or not np.isfinite(at_s) or at_s < 0:
        raise SiamEventError(f"{flag}-s must be a finite number of seconds >= 0, got {at_s}")
    return int(stream.t_first) + int(round(at_s * 1e6))


def open_input_events(input_path: str | os.PathLike) -> EventStream:
    """The events of an event file or a sequence directory, read window by window."""
    from siamevent.data.sequence import Sequence, is_sequence_dir
    from siamevent.events.streamed import open_event_source

    input_path = Path(input_path)
    if input_path.is_dir() and is_sequence_dir(input_path):
        return Sequence(input_path).event_source()
    return open_event_source(input_path)


def render_still(input_path: str | os.PathLike, out_path: str | os.PathLike, *, at_s: float | None = None,
                 at_us: int | None = None, window_ms: float = 1000.0 / 30.0, zoom: int | None = None) -> dict:
    """``siamevent render INPUT --at-s T --out frame.png``: the still of :func:`write_sensor_view`.

    Returns ``{"out", "t_us", "zoom", "events"}``. ``zoom`` defaults to the video's scale.
    """
    from siamevent.io_utils import OutputPathError, check_output_file
    from siamevent.tracking.render import video_scale

    out_path = Path(out_path)
    if out_path.suffix.lower() not in STILL_SUFFIXES:
        raise OutputPathError(f"--out {out_path}: a still is written as {', '.join(STILL_SUFFIXES)}; "
                              "give such a name (or .mp4/.gif without --at-s for a video)")
    check_output_file(out_path, "--out", [input_path])
    if not (np.isfinite(window_ms) and window_ms > 0):
        raise SiamEventError(f"--window-ms must be a positive number of milliseconds, got {window_ms}")
    stream = open_input_events(input_path)
    t_us = time_in_recording(stream, at_s, at_us)
    zoom = video_scale(stream.width, stream.height) if zoom is None else int(zoom)
    window_us = max(int(round(window_ms * 1000)), 1)
    _, shown = write_sensor_view(stream, t_us, out_path, window_us=window_us, zoom=zoom)
    return {"out": str(out_path), "t_us": t_us, "zoom": zoom, "events": shown}


def select_box(stream: EventStream, t_us: int, window_us: int) -> tuple[float, float, float, float]:
    """Let a person drag the init box on the events of ``(t_us - window_us, t_us]`` (OpenCV's ROI
    selector); returns it in sensor pixels. A clear error where there is no display or GUI."""
    import cv2

    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise SiamEventError(
            "--select opens a window, and there is no display (DISPLAY is not set); pick the box with "
            "siamevent render INPUT --at-s T --out frame.png and pass --init x,y,w,h"
        )
    if "GUI: NONE" in " ".join(cv2.getBuildInformation().split()):
        raise SiamEventError(
            "--select needs OpenCV with a GUI, and this one is a -headless build; pip uninstall "
            "opencv-contrib-python-headless && pip install opencv-contrib-python (or pass --init x,y,w,h)"
        )
    from siamevent.tracking.render import event_image, video_scale

    zoom = video_scale(stream.width, stream.height)
    title = "siamevent: drag the target's box, then Enter (c cancels)"
    x, y, w, h = cv2.selectROI(title, event_image(window_at(stream, t_us, window_us), zoom), showCrosshair=True)
    cv2.destroyWindow(title)
    if w <= 0 or h <= 0:
        raise SiamEventError("--select: no box was drawn (cancelled); draw one, or pass --init x,y,w,h")
    return x / zoom, y / zoom, w / zoom, h / zoom
