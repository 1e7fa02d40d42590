"""AEDAT 4 (iniVation DV) through the ``aedat`` package's ``Decoder``.

The first event stream in the file is read; IMU, trigger and frame packets are skipped.
:func:`read_aedat4_frame_times` reads the times of the APS frames instead (benchmark GT rows
are aligned with them).
A file cut off mid-packet yields the events of its complete packets, with a warning.
"""

from __future__ import annotations

from collections.abc import Iterator

import warnings

import numpy as np

from siamevent.errors import EventFormatError
from siamevent.events.container import EventStream
from siamevent.events.formats.common import (
    LibraryMessageWarning,
    import_optional,
    is_decoder_failure,
    native_output,
    library_errors,
    rechunk,
    require_magic,
    stream_from_array,
    warn_truncated,
)

MAGIC = b"#!AER-DAT4.0"


def _open(path):
    require_magic(path, MAGIC, "AEDAT 4")
    aedat = import_optional("aedat", "aedat", path, "AEDAT 4")
    with library_errors(path, "aedat"), native_output():  # a panic prints its own backtrace to fd 2
        decoder = aedat.Decoder(str(path))
        streams = decoder.id_to_stream()
    event_ids = sorted(sid for sid, info in streams.items() if info.get("type") == "events")
    if not event_ids:
        kinds = sorted({info.get("type") for info in streams.values()})
        raise EventFormatError(path, f"AEDAT 4 file holds no event stream (only {kinds})")
    stream_id = event_ids[0]
    return decoder, stream_id, streams[stream_id].get("width"), streams[stream_id].get("height")


def _packets(path, decoder) -> Iterator[dict]:
    packets = iter(decoder)
    while True:
        try:
            with native_output() as printed:
                packet = next(packets)
        except StopIteration:
            return
        except BaseException as exc:  # the decoder fails (or panics) on a packet cut short
            if not is_decoder_failure(exc):
                raise
            said = f"; it printed: {printed.one_line}" if printed.one_line else ""
            warn_truncated(path, f"aedat stopped at a damaged packet ({str(exc)[:200]}{said})")
            return
        if printed.one_line:
            warnings.warn(f"{path}: aedat printed: {printed.one_line}", LibraryMessageWarning, stacklevel=2)
        yield packet


def _event_packets(path, decoder, stream_id) -> Iterator[np.ndarray]:
    for packet in _packets(path, decoder):
        if packet.get("stream_id") == stream_id and "events" in packet:
            yield packet["events"]


def read_aedat4_frame_times(path) -> np.ndarray:
    """The time ``t`` (µs; DV's frame timestamp, the start of exposure) of every APS frame of the
    file's first frame stream, in file order. One pass over the file; events are not kept."""
    decoder, _, _, _ = _open(path)
    frame_ids = sorted(sid for sid, info in decoder.id_to_stream().items() if info.get("type") == "frame")
    if not frame_ids:
        raise EventFormatError(path, "AEDAT 4 file holds no frame stream (no APS frames to align GT rows with)")
    times = [int(packet["frame"]["t"]) for packet in _packets(path, decoder)
             if packet.get("stream_id") == frame_ids[0] and "frame" in packet]
    return np.array(times, dtype=np.int64)


def iter_aedat4_chunks(path, chunk_size: int, *, width=None, height=None) -> Iterator[EventStream]:
    decoder, stream_id, file_width, file_height = _open(path)
    width, height = width or file_width, height or file_height
    for chunk in rechunk(_event_packets(path, decoder, stream_id), chunk_size):
        yield stream_from_array(chunk, width, height, sort=False, source=path)


def read_aedat4(path, *, width=None, height=None, sort=False) -> EventStream:
    decoder, stream_id, file_width, file_height = _open(path)
    packets = list(_event_packets(path, decoder, stream_id))
    width, height = width or file_width, height or file_height
    if not packets:
        return EventStream.empty(width or 0, height or 0)
    return stream_from_array(np.concatenate(packets), width, height, sort=sort, source=path)
