"""A validating relay in front of dv-processing's ``NetworkReader``: it sees a DV stream's sizes first.

``NetworkReader`` allocates whatever a stream's length fields claim (a first message that
claims 4 GB drove a reader to 4.4 GB), reads a header followed by garbage as an empty
stream that ended normally, and cannot tell a server that reset the connection from one
that finished. So ``dv://`` inputs are read through :class:`StreamGuard`: a small process
that connects to the server, reads the DV network framing (:mod:`siamevent.live.dv_protocol`
writes it: a size-prefixed ``IOHeader``, then packets of int32 stream id, int32 size and a
payload), checks every size and identifier before it forwards the bytes to a
``NetworkReader`` connected to it on loopback, and keeps the last word on how the stream
ended: cleanly, or why not (garbage, a size over :data:`MAX_PACKET_BYTES`, a cut mid-packet,
a reset). The relay is a process of its own because ``NetworkReader`` holds the GIL while it
waits for the header: a relay thread beside it could never send one.
"""

from __future__ import annotations

import errno
import multiprocessing
import os
import select
import socket
import struct
import time
import xml.etree.ElementTree as ElementTree

from siamevent.live import LiveStreamError

try:  # to see how much the reader has yet to read (Linux, most POSIX systems)
    import fcntl
    import termios
except ImportError:
    fcntl = termios = None

#: the largest stream header accepted (one of dv-processing's is about 1 KB)
MAX_HEADER_BYTES = 1 << 20
#: the largest packet accepted: 4 M events uncompressed, seconds of a fast camera
MAX_PACKET_BYTES = 64 << 20
#: how long the server may take to send its header once connected
HEADER_TIMEOUT_S = 10.0
#: how long connecting to the server may take
CONNECT_TIMEOUT_S = 10.0
#: how often the relay looks whether its parent and its reader are still there
CHECK_S = 0.5
#: how long the relay waits, at the end, for the reader to read what was sent, and then some more
CLOSE_WAIT_S = 5.0
END_GRACE_S = 0.2
#: the relay's reads from the server
READ_BYTES = 1 << 18
LOOPBACK = "127.0.0.1"
#: the ``IOHeader`` and ``PacketHeader`` framing
_U32 = struct.Struct("<I")
_PACKET_HEADER = struct.Struct("<ii")


class _Malformed(Exception):
    """The server's bytes break the DV framing; the message says how."""


class _ReaderGone(Exception):
    """The ``NetworkReader`` side closed (the tracking run is over)."""


class _ServerEnded(Exception):
    """The server closed its side of the connection (``partial``: bytes of an unfinished message)."""

    def __init__(self, partial: int):
        super().__init__(partial)
        self.partial = partial


def format_url(host: str, port: int) -> str:
    """``dv://HOST:PORT``, with an IPv6 address in brackets (``dv://[::1]:7777``)."""
    return f"dv://[{host}]:{port}" if ":" in host else f"dv://{host}:{port}"


def _u32(data, offset: int) -> int:
    if offset < 0 or offset + 4 > len(data):
        raise _Malformed("an offset points outside the message")
    return _U32.unpack_from(data, offset)[0]


def _table_field(data, table: int, index: int) -> int | None:
    """Where field ``index`` of the flatbuffer table at ``table`` lies, or None when it is absent."""
    vtable = table - struct.unpack_from("<i", data, table)[0] if 0 <= table <= len(data) - 4 else -1
    if vtable < 0 or vtable + 4 > len(data):
        raise _Malformed("a table's layout points outside the message")
    vtable_size = struct.unpack_from("<H", data, vtable)[0]
    slot = vtable + 4 + 2 * index
    if slot + 2 > vtable + vtable_size or slot + 2 > len(data):
        return None
    offset = struct.unpack_from("<H", data, slot)[0]
    return table + offset if offset else None


def parse_header(body: bytes) -> tuple[int, dict[int, str]]:
    """An ``IOHeader`` flatbuffer -> (compression, ``{stream id: type identifier}``); :class:`_Malformed` if it is none."""
    if len(body) < 8 or body[4:8] != b"IOHE":
        raise _Malformed("not a DV stream header (no IOHE identifier)")
    root = _u32(body, 0)
    compression_at = _table_field(body, root, 0)
    compression = struct.unpack_from("<i", body, compression_at)[0] if compression_at is not None else 0
    info_at = _table_field(body, root, 2)  # fields: compression, dataTablePosition, infoNode
    if info_at is None:
        raise _Malformed("the stream header describes no streams")
    start = info_at + _u32(body, info_at)
    length = _u32(body, start)
    if start + 4 + length > len(body):
        raise _Malformed("the stream header's description runs past its end")
    try:
        tree = ElementTree.fromstring(body[start + 4:start + 4 + length])
    except ElementTree.ParseError:
        raise _Malformed("the stream header's description is not DV's XML") from None
    streams = {}
    for node in tree.iter("node"):
        path = node.get("path", "")
        parts = path.strip("/").split("/")
        if len(parts) == 2 and parts[0] == "outInfo" and parts[1].isdigit():
            kinds = [a.text or "" for a in node.findall("attr") if a.get("key") == "typeIdentifier"]
            streams[int(parts[1])] = kinds[0] if kinds else ""
    if not streams:
        raise _Malformed("the stream header describes no streams")
    return compression, streams


def check_packet(payload: bytes, kind: str) -> None:
    """An uncompressed packet's payload: a size-prefixed flatbuffer of type ``kind``, its event vector inside it."""
    if _u32(payload, 0) != len(payload) - 4:
        raise _Malformed("a packet's own size disagrees with its header's")
    buffer = memoryview(payload)[4:]
    if kind and bytes(buffer[4:8]) != kind.encode():
        raise _Malformed(f"a packet is not of its stream's type {kind}")
    if kind == "EVTS":
        vector_at = _table_field(buffer, _u32(buffer, 0), 0)
        if vector_at is not None:
            start = vector_at + _u32(buffer, vector_at)
            if start + 4 + 16 * _u32(buffer, start) > len(buffer):
                raise _Malformed("a packet's events run past its end")


class _Relay:
    """The relay process's state: the server connection, the reader's, and what is buffered from the server."""

    def __init__(self, server: socket.socket, reader: socket.socket, parent_pid: int):
        self.server, self.reader, self.parent_pid = server, reader, parent_pid
        self.buffer = bytearray()

    def fill(self, deadline: float | None) -> None:
        """Read more from the server; :class:`TimeoutError` past ``deadline``."""
        while True:
            if os.getppid() != self.parent_pid:
                raise _ReaderGone
            wait = CHECK_S if deadline is None else min(CHECK_S, deadline - time.monotonic())
            if wait <= 0:
                raise TimeoutError
            ready, _, _ = select.select([self.server, self.reader], [], [], wait)
            if self.reader in ready:
                try:
                    if not self.reader.recv(4096):
                        raise _ReaderGone
                except OSError:
                    raise _ReaderGone from None
            if self.server in ready:
                data = self.server.recv(READ_BYTES)  # OSError: a reset, for the caller to word
                if not data:
                    raise _ServerEnded(len(self.buffer))
                self.buffer += data
                return

    def take(self, count: int, deadline: float | None = None) -> bytes:
        while len(self.buffer) < count:
            self.fill(deadline)
        data = bytes(self.buffer[:count])
        del self.buffer[:count]
        return data

    def header(self) -> tuple[bytes, int, dict[int, str]]:
        deadline = time.monotonic() + HEADER_TIMEOUT_S
        try:
            size = _U32.unpack(self.take(4, deadline))[0]
            if not 8 <= size <= MAX_HEADER_BYTES:
                raise _Malformed(f"its first bytes are not a DV stream header (they claim a {size:,}-byte header)")
            body = self.take(size, deadline)
        except _ServerEnded as exc:
            raise _Malformed(f"it closed the connection after {exc.partial} bytes, before a whole "
                             "DV stream header") from None
        except TimeoutError:
            got = f"only {len(self.buffer)} bytes" if self.buffer else "nothing"
            raise _Malformed(f"it sent {got} within {HEADER_TIMEOUT_S:g} s, not a DV stream header") from None
        return _U32.pack(size) + body, *parse_header(body)

    def packets(self, compression: int, streams: dict[int, str]):
        """Forward whole, checked packets until the server ends: each read's complete packets in one send."""
        while True:
            out = [*self.packet(compression, streams)]  # waits for the server
            # then the packets already here; one that is incomplete or bad waits for the next round,
            # so that the good ones before it are forwarded first
            while len(self.buffer) >= 8:
                size = _PACKET_HEADER.unpack_from(self.buffer)[1]
                if len(self.buffer) < 8 + size:  # packet() would wait for the rest; a bad size it refuses
                    break
                try:
                    out.extend(self.packet(compression, streams))
                except _Malformed:
                    break
            self.send(b"".join(out))

    def packet(self, compression: int, streams: dict[int, str]) -> tuple[bytes, bytes]:
        """The next packet's header and payload, checked; the buffer is untouched when it is bad."""
        head = self.take(8)
        stream_id, size = _PACKET_HEADER.unpack(head)
        try:
            if stream_id not in streams:
                raise _Malformed(f"a packet for stream {stream_id}, which the header does not describe")
            if not 4 < size <= MAX_PACKET_BYTES:
                raise _Malformed(f"a packet claims {size:,} bytes (at most {MAX_PACKET_BYTES:,} are accepted)")
            payload = self.take(size)
            if compression == 0:
                try:
                    check_packet(payload, streams[stream_id])
                except _Malformed:
                    self.buffer[:0] = payload
                    raise
        except _Malformed:
            self.buffer[:0] = head
            raise
        return head, payload

    def send(self, data: bytes) -> None:
        try:
            self.reader.sendall(data)
        except OSError:
            raise _ReaderGone from None


def _relay(host: str, port: int, url: str, report, parent_pid: int) -> None:
    """The relay process: connect, report ``("listening", port)`` or ``("error", text)``, relay, report the end."""
    try:
        server = socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S)
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        report.send(("error", f"{url}: cannot connect ({reason}); "
                              "is a DV event stream (e.g. siamevent replay) serving there?"))
        return
    server.settimeout(None)
    with server, socket.create_server((LOOPBACK, 0)) as listener:
        report.send(("listening", listener.getsockname()[1]))
        listener.settimeout(CONNECT_TIMEOUT_S)
        try:
            reader, _ = listener.accept()
        except OSError:
            return
        relay = _Relay(server, reader, parent_pid)
        verdict = ("end", None)
        try:
            header, compression, streams = relay.header()
            relay.send(header)
            relay.packets(compression, streams)
        except _Malformed as exc:
            verdict = ("error", f"{url}: the server's data is not a DV event stream: {exc}")
        except _ServerEnded as exc:
            if exc.partial:
                verdict = ("error", f"{url}: the stream was cut in the middle of a message "
                                    f"({exc.partial} bytes of it arrived): the server stopped or failed mid-send")
        except _ReaderGone:
            return
        except OSError as exc:  # from the server's socket: the relay's own sends raise _ReaderGone
            if exc.errno == errno.ECONNRESET:
                verdict = ("error", f"{url}: the server reset the connection: the stream was cut short "
                                    "(the server failed or was killed)")
            else:
                verdict = ("error", f"{url}: reading the stream failed ({exc.strerror or exc})")
        # the verdict goes first, so that whoever sees the reader's end can already read it
        report.send(verdict)
        _let_reader_take_everything(reader)
        try:
            reader.shutdown(socket.SHUT_WR)
        except OSError:
            pass
        reader.close()


def _let_reader_take_everything(reader: socket.socket) -> None:
    """Wait until the reader has read what was sent, then :data:`END_GRACE_S` more: a ``NetworkReader``
    that sees the end of the stream right behind its last packets drops them."""
    deadline = time.monotonic() + CLOSE_WAIT_S
    while time.monotonic() < deadline:
        try:
            unsent = struct.unpack("i", fcntl.ioctl(reader.fileno(), termios.TIOCOUTQ, b"\0" * 4))[0]
        except (OSError, AttributeError):  # cannot tell: the grace alone
            break
        if not unsent:
            break
        time.sleep(0.01)
    time.sleep(END_GRACE_S)


class StreamGuard:
    """Connect to ``host:port`` (an address) through a relay process; :attr:`port` is where a
    ``NetworkReader`` connects. Messages name the stream ``url`` (by default ``dv://host:port``).

    Raises :class:`LiveStreamError` when the server cannot be reached. :meth:`problem` is the
    relay's last word once the stream ended: None for a clean end, else a one-line reason.
    """

    def __init__(self, host: str, port: int, url: str | None = None):
        self.url = url or format_url(host, port)
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        self._reports, report = context.Pipe(duplex=False)
        self._process = context.Process(target=_relay, args=(host, int(port), self.url, report, os.getpid()),
                                        name="siamevent-dv-relay", daemon=True)
        self._process.start()
        report.close()
        self._problem: str | None = None
        self._ended = False
        first = self._next(CONNECT_TIMEOUT_S + 5.0)
        if first is None or first[0] != "listening":
            self.close()
            raise LiveStreamError(first[1] if first else f"{self.url}: the relay to the stream did not start")
        self.port = int(first[1])

    def _next(self, timeout: float):
        try:
            if self._reports.poll(timeout):
                return self._reports.recv()
        except (EOFError, OSError):
            pass
        return None

    def problem(self, timeout: float = 2.0) -> str | None:
        """Why the stream did not end cleanly (None if it did, or the relay said nothing within ``timeout``)."""
        if not self._ended:
            verdict = self._next(timeout)
            if verdict is not None:
                self._ended = True
                self._problem = verdict[1] if verdict[0] == "error" else None
        return self._problem

    def close(self) -> None:
        self._process.join(timeout=0.5)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout=5.0)
        self._reports.close()
