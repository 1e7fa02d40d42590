"""AEDAT 2.0 (jAER) with the DVS128 address layout, decoded with NumPy.

After ``#`` header lines come big-endian records ``(u32 address, u32 timestamp µs)``;
``x = 127 - ((a >> 1) & 127)``, ``y = (a >> 8) & 127``, ``p = a & 1`` on a 128×128 sensor.
Timestamps that wrap past 2**32 µs (71 min) are unwrapped.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np

from siamevent.errors import EventFormatError
from siamevent.events.container import EventStream
from siamevent.events.formats.common import warn_truncated

MAGIC = b"#!AER-DAT2.0"
SENSOR_SIZE = (128, 128)
RECORD_DTYPE = np.dtype([("address", ">u4"), ("t", ">u4")])
WRAP = 1 << 32


def parse_header(path) -> tuple[int, str | None]:
    """Return the byte offset of the first record and the AEChip class named in the header."""
    chip = None
    with open(path, "rb") as handle:
        first = handle.readline()
        if not first.startswith(MAGIC):
            found = first[:16]
            version = "other AEDAT version" if first.startswith(b"#!AER-DAT") else "no AEDAT 2.0 magic"
            raise EventFormatError(
                path,
                f"not an AEDAT 2.0 file ({version}): expected {MAGIC!r} as the first line, found {found!r}; "
                "AEDAT 4 files use the .aedat4 extension",
            )
        offset = len(first)
        while True:
            line = handle.readline()
            if not line.startswith(b"#"):
                break
            offset += len(line)
            if line.startswith(b"# AEChip:"):
                chip = line.split(b":", 1)[1].strip().decode("ascii", "replace")
    if chip is not None and "DVS128" not in chip:
        raise EventFormatError(
            path,
            f"AEChip '{chip}' is not a DVS128; only the DVS128 address layout is supported for AEDAT 2.0 "
            "(convert the recording to AEDAT 4 or HDF5 with jAER/dv first)",
        )
    return offset, chip


def _records(path) -> tuple[np.ndarray, int]:
    """Memory-map the records (so chunked reading stays bounded in memory); also their byte offset."""
    offset, _ = parse_header(path)
    payload = os.path.getsize(path) - offset
    count, tail = divmod(payload, RECORD_DTYPE.itemsize)
    if tail:
        warn_truncated(path, f"{tail} trailing bytes do not form a full 8-byte record")
    if count == 0:
        with open(path, "rb") as handle:
            handle.seek(max(offset - 1, 0))
            ends_with_newline = handle.read(1) == b"\n"
        if not ends_with_newline:
            warn_truncated(path, "the file ends inside its header, before any event record")
        return np.zeros(0, dtype=RECORD_DTYPE), offset
    return np.memmap(path, dtype=RECORD_DTYPE, mode="r", offset=offset, shape=(count,)), offset


def _decode(
    records: np.ndarray, wraps_before: int, previous_t: int | None, *, path=None, first_index: int = 0,
    data_offset: int = 0,
) -> tuple[dict, int, int | None]:
    address = records["address"].astype(np.int64)
    raw_t = records["t"].astype(np.int64)
    # A drop of more than half the counter range is a wrap, not disorder.
    steps = np.diff(raw_t, prepend=raw_t[:1] if previous_t is None else [previous_t % WRAP])
    # A rise of at least half the range cannot be told from a step backwards on a
    # 32-bit counter, and real recordings never pause for 35 minutes between two
    # events: it is a corrupt timestamp. Unwrapped, the drop back that follows it
    # would count as a wrap and shift every later event by 2**32 us (71.6 min).
    jumps = np.flatnonzero(steps >= WRAP // 2)
    if len(jumps):
        k = int(jumps[0])
        index = first_index + k
        before = int(raw_t[k - 1]) if k else int(previous_t % WRAP)
        raise EventFormatError(
            path,
            f"record {index} (byte {data_offset + index * RECORD_DTYPE.itemsize}) has timestamp {int(raw_t[k])} us "
            f"after {before} us, a jump of {(int(raw_t[k]) - before) / 60e6:.1f} min that a 32-bit AEDAT 2.0 "
            "counter cannot make: the timestamp is corrupt. Keep the valid prefix with "
            f"`head -c {data_offset + index * RECORD_DTYPE.itemsize} FILE > PREFIX.aedat`",
        )
    wraps = wraps_before + np.cumsum(steps < -(WRAP // 2))
    t = raw_t + wraps * WRAP
    fields = {
        "x": 127 - ((address >> 1) & 127),
        "y": (address >> 8) & 127,
        "t": t,
        "p": address & 1,
    }
    last_t = int(t[-1]) if len(t) else previous_t
    return fields, int(wraps[-1]) if len(wraps) else wraps_before, last_t


def read_aedat2(path, *, width=None, height=None, sort=False) -> EventStream:
    records, offset = _records(path)
    fields, _, _ = _decode(records, 0, None, path=path, data_offset=offset)
    return EventStream.from_arrays(
        **fields, width=width or SENSOR_SIZE[0], height=height or SENSOR_SIZE[1], sort=sort, source=path
    )


def iter_aedat2_chunks(path, chunk_size: int, *, width=None, height=None) -> Iterator[EventStream]:
    records, offset = _records(path)
    wraps, last_t = 0, None
    for start in range(0, len(records), chunk_size):
        fields, wraps, last_t = _decode(
            records[start:start + chunk_size], wraps, last_t, path=path, first_index=start, data_offset=offset
        )
        yield EventStream.from_arrays(
            **fields, width=width or SENSOR_SIZE[0], height=height or SENSOR_SIZE[1], source=path
        )
