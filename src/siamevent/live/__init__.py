"""Tracking a live event stream: DV network streams, cameras, and a replay server.

* :mod:`siamevent.live.sources` opens ``dv://HOST:PORT`` and ``camera[:SERIAL]``
  behind one small interface (:class:`~siamevent.live.sources.EventSource`) that
  yields :class:`~siamevent.events.EventStream` chunks and knows the sensor size.
* :mod:`siamevent.live.loop` is the real-time scheduler: updates at
  ``t_first + k * N`` ms on the stream's clock, skipping to the newest due update
  when the tracker falls behind, with a bounded event buffer.
* :mod:`siamevent.live.replay` serves any recording siamevent reads as a DV
  network stream, paced in real time, through :mod:`siamevent.live.server`, which
  writes dv-processing's wire format (:mod:`siamevent.live.dv_protocol`) itself.

dv-processing (``pip install "siamevent[live]"``) is imported on first use only, and
only to read streams and cameras: the replay server does not need it.
"""

from __future__ import annotations

from siamevent.errors import SiamEventError

INSTALL_HINT = 'pip install "siamevent[live]"'


class LiveStreamError(SiamEventError):
    """A live stream cannot be opened or read: bad URL, nothing listening, no camera, no dv-processing."""


def require_dv():
    """The ``dv_processing`` module, or a one-line :class:`LiveStreamError` naming the extra to install."""
    try:
        import dv_processing
    except ImportError:
        raise LiveStreamError(f"live streams need dv-processing, which is not installed: {INSTALL_HINT}") from None
    return dv_processing
