"""Event Stream ``.es`` files (DVS and ATIS types) through ``faery``.

Every event faery decodes is kept, including the reset burst some ATIS recordings
start with, because that is what the reference decode counts. faery decodes a
file cut off mid-record silently up to the cut, so DVS and ATIS files are first
walked record by record (:func:`ends_inside_a_record`, the state machine of the
format's specification, github.com/neuromorphic-paris/event_stream): a file that
ends inside an event warns with ``TruncatedFileWarning``, as the other camera
formats do.
"""

from __future__ import annotations

from collections.abc import Iterator

import warnings

import numba as nb
import numpy as np

from siamevent.events.container import EventStream
from siamevent.events.formats.common import (
    LibraryMessageWarning,
    warn_truncated,
    import_optional,
    native_output,
    library_errors,
    rechunk,
    require_magic,
    stream_from_array,
)

MAGIC = b"Event Stream"
#: Event Stream 2.x: the stream type is byte 15; DVS and ATIS events start after the sensor size, at byte 20
TYPE_BYTE = 15
EVENTS_START = 20
DVS_TYPE, ATIS_TYPE = 1, 2
#: bytes of one DVS or ATIS event (byte 0 with the time step, then x and y as two bytes each)
EVENT_BYTES = 5


@nb.njit(cache=True, nogil=True)
def _record_end(data, start, atis):
    """Where the record walk from ``start`` ends: ``len(data)`` for a whole file, more for a cut one.

    In the idle state a DVS file's 0xFF (overflow) and 0xFE (reset) bytes, and an ATIS file's
    0b111111xx (overflow, or reset for xx = 00), stand alone; any other byte opens a 5-byte event.
    """
    i = start
    n = len(data)
    while i < n:
        byte = data[i]
        alone = (byte >> 2) == 0b111111 if atis else byte >= 0xFE
        i += 1 if alone else EVENT_BYTES
    return i


def ends_inside_a_record(path) -> bool:
    """Whether a DVS or ATIS Event Stream file ends part-way through an event (False for other types)."""
    data = np.memmap(path, dtype=np.uint8, mode="r")
    if len(data) <= EVENTS_START or data[TYPE_BYTE] not in (DVS_TYPE, ATIS_TYPE):
        return False
    return _record_end(data, EVENTS_START, data[TYPE_BYTE] == ATIS_TYPE) > len(data)


def _open(path, width, height):
    require_magic(path, MAGIC, "Event Stream")
    faery = import_optional("faery", "faery", path, "Event Stream")
    with library_errors(path, "faery"), native_output():  # a panic prints its own backtrace to fd 2
        decoder = faery.events_stream_from_file(path, file_type="es")
        file_width, file_height = decoder.dimensions()
    if ends_inside_a_record(path):
        warn_truncated(path, "the file ends inside an event record")
    return decoder, width or file_width, height or file_height


def _packets(path, decoder) -> Iterator[np.ndarray]:
    packets = iter(decoder)
    while True:
        with library_errors(path, "faery"), native_output() as printed:
            packet = next(packets, None)
        if printed.one_line:
            warnings.warn(f"{path}: faery printed: {printed.one_line}", LibraryMessageWarning, stacklevel=2)
        if packet is None:
            return
        yield packet


def read_event_stream(path, *, width=None, height=None, sort=False) -> EventStream:
    decoder, width, height = _open(path, width, height)
    packets = list(_packets(path, decoder))
    if not packets:
        return EventStream.empty(width, height)
    return stream_from_array(np.concatenate(packets), width, height, sort=sort, source=path)


def iter_event_stream_chunks(path, chunk_size: int, *, width=None, height=None) -> Iterator[EventStream]:
    decoder, width, height = _open(path, width, height)
    for chunk in rechunk(_packets(path, decoder), chunk_size):
        yield stream_from_array(chunk, width, height, sort=False, source=path)
