"""The DV network stream's wire format for one event stream, as dv-processing writes it.

A client of ``dv.io.NetworkWriter`` receives, once, a size-prefixed ``IOHeader``
flatbuffer (identifier ``IOHE``: compression ``NONE``, no data table, and the stream's
description as DV's XML configuration tree), then one packet per batch: a
``PacketHeader`` (int32 stream id, int32 size) and a size-prefixed ``EventPacket``
flatbuffer (identifier ``EVTS``: one vector of 16-byte ``Event`` structs, int64
timestamp in us, int16 x, int16 y, bool polarity, 3 bytes of padding).

Both layouts are fixed apart from their lengths, so they are written here with
:mod:`struct` and numpy: an event packet costs one array copy instead of
dv-processing's event-by-event ``EventStore``. They match what dv-processing 2.1
writes byte for byte, and its ``NetworkReader`` reads them
(``tests/test_dv_protocol.py``).
"""

from __future__ import annotations

import struct
from xml.sax.saxutils import escape

import numpy as np

#: one event on the wire: the AEDAT 4 ``Event`` struct
WIRE_EVENT = np.dtype({"names": ["t", "x", "y", "p"], "formats": ["<i8", "<i2", "<i2", "u1"],
                       "offsets": [0, 8, 10, 12], "itemsize": 16})

# EventPacket table: root offset 16, identifier, 2 bytes of padding, the vtable (1 field at +4,
# table size 8), the table (vtable back-offset 6, the vector 4 bytes on); the vector's
# length and elements follow.
_EVENT_PACKET_HEAD = struct.pack("<I4s2x3HiI", 16, b"EVTS", 6, 8, 4, 6, 4)

_INFO_NODE = """<dv version="2.0">
    <node name="outInfo" path="/outInfo/">
        <node name="{id}" path="/outInfo/{id}/">
            <attr key="compression" type="string">NONE</attr>
            <attr key="originalModuleName" type="string">{module}</attr>
            <attr key="originalOutputName" type="string">{name}</attr>
            <attr key="typeIdentifier" type="string">EVTS</attr>
            <node name="info" path="/outInfo/{id}/info/">
                <attr key="sizeX" type="int">{width}</attr>
                <attr key="sizeY" type="int">{height}</attr>
                <attr key="source" type="string">{source}</attr>
            </node>
        </node>
    </node>
</dv>
"""


def io_header(width: int, height: int, *, source: str, name: str = "events", stream_id: int = 0,
              module: str = "dv-processing") -> bytes:
    """The size-prefixed ``IOHeader`` a client receives first: one ``width`` x ``height`` event stream."""
    info = _INFO_NODE.format(id=int(stream_id), module=escape(module), name=escape(name),
                             width=int(width), height=int(height), source=escape(source)).encode()
    string = struct.pack("<I", len(info)) + info + b"\0"
    string += b"\0" * (-len(string) % 4)
    # flatbuffers aligns the int64 to 8 bytes from the buffer's end: padding before the string.
    padding = -len(string) % 8
    # Root offset 24, identifier, 6 bytes of padding, the vtable (3 fields: compression at +4,
    # infoNode at +8, dataTablePosition at +12; table size), then the table: vtable back-offset
    # 10, compression 0 (NONE), the offset on to the string, dataTablePosition -1 (no table).
    head = struct.pack("<I4s6x5HiiIq", 24, b"IOHE", 10, 20 + padding, 4, 12, 8, 10, 0, 12 + padding, -1)
    body = head + b"\0" * padding + string
    return struct.pack("<I", len(body)) + body


def event_packet(events: np.ndarray, stream_id: int = 0) -> bytes:
    """One packet of ``events`` (a structured array with ``t``, ``x``, ``y``, ``p``), header included."""
    wire = np.zeros(len(events), dtype=WIRE_EVENT)  # zeros: the padding bytes are sent too
    wire["t"], wire["x"], wire["y"] = events["t"], events["x"], events["y"]
    wire["p"] = events["p"] != 0
    body = _EVENT_PACKET_HEAD + struct.pack("<I", len(wire)) + wire.tobytes()
    return struct.pack("<iiI", int(stream_id), len(body) + 4, len(body)) + body
