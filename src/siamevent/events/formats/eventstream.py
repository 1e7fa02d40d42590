"""Event Stream ``.es`` files (DVS and ATIS types) through ``faery``.

Every event faery decodes is kept, including the reset burst some ATIS recordings
start with, because that is what the reference decode counts. faery decodes a
file cut off mid-record silently up to the cut.
"""

from __future__ import annotations

from collections.abc import Iterator

import warnings

import numpy as np

from siamevent.events.container import EventStream
from siamevent.events.formats.common import (
    LibraryMessageWarning,
    import_optional,
    native_output,
    library_errors,
    rechunk,
    require_magic,
    stream_from_array,
)

MAGIC = b"Event Stream"


def _open(path, width, height):
    require_magic(path, MAGIC, "Event Stream")
    faery = import_optional("faery", "faery", path, "Event Stream")
    with library_errors(path, "faery"):
        decoder = faery.events_stream_from_file(path, file_type="es")
        file_width, file_height = decoder.dimensions()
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
