"""A DV network event-stream server on plain sockets: what ``dv.io.NetworkWriter`` does, without its busy core.

dv-processing's ``NetworkWriter`` keeps one core busy at any event rate, even with no
client (1.79 CPU s over 2 s, docs/performance.md), which on a small machine takes a
core from the tracker it serves. This server sends the same bytes
(:mod:`siamevent.live.dv_protocol`) from the caller's thread and waits in ``select``
between packets, so it costs CPU only for what it sends.

Every client gets the ``IOHeader`` when it connects, then each later packet. Sockets are
non-blocking and each client has its own queue of unsent bytes, so a client that reads
slowly, or never, holds up nobody else: it is dropped once its queue passes
:data:`MAX_BACKLOG_BYTES` or it has taken nothing for :data:`SEND_TIMEOUT_S`. What a client
sends is read and thrown away (a DV client sends nothing), and a client that closes is
dropped at once. :meth:`EventStreamServer.close` ends every client's stream with an orderly
TCP close, which a ``NetworkReader`` sees as the end of the stream; ``close(abort=True)``
resets the connections instead, so that a client can tell a failed server from a finished one.
"""

from __future__ import annotations

import collections
import select
import socket
import struct
import time

from siamevent.live.dv_protocol import event_packet, io_header

#: how long a client with bytes waiting may take nothing before it is dropped
SEND_TIMEOUT_S = 5.0
#: the most unsent bytes one client may have queued before it is dropped (2 s at 1 M events/s)
MAX_BACKLOG_BYTES = 32 << 20
#: how long a client must stay connected to count as one (a port probe connects and closes at once)
SETTLE_S = 0.2
#: how long an orderly close waits for the clients to take what is queued for them
CLOSE_FLUSH_S = 2.0


class _Client:
    """One connection and the bytes queued for it."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.queue: collections.deque[memoryview] = collections.deque()
        self.queued = 0
        self.connected_at = self.progress_at = time.monotonic()

    def push(self, data: bytes) -> None:
        if not self.queued:
            self.progress_at = time.monotonic()
        self.queue.append(memoryview(data))
        self.queued += len(data)

    def flush(self) -> None:
        """Send what the socket takes now; :class:`OSError` when the client is gone."""
        while self.queue:
            try:
                sent = self.sock.send(self.queue[0])
            except (BlockingIOError, InterruptedError):
                return
            self.progress_at = time.monotonic()
            self.queued -= sent
            if sent == len(self.queue[0]):
                self.queue.popleft()
            else:
                self.queue[0] = self.queue[0][sent:]

    def stalled(self, now: float) -> bool:
        return self.queued > MAX_BACKLOG_BYTES or (self.queued > 0 and now - self.progress_at > SEND_TIMEOUT_S)


class EventStreamServer:
    """Listen on ``host:port`` (an IPv4 or IPv6 address) and serve one ``width`` x ``height`` event stream.

    Raises :class:`OSError` when it cannot listen (the caller words the error).
    """

    def __init__(self, host: str, port: int, width: int, height: int, *, source: str):
        self._header = io_header(width, height, source=source)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._listener = socket.create_server((host, int(port)), family=family)
        self._listener.setblocking(False)
        self.port = self._listener.getsockname()[1]
        self._clients: list[_Client] = []
        self.dropped = 0

    @property
    def client_count(self) -> int:
        return len(self._clients)

    def settled_count(self) -> int:
        """Clients connected for at least :data:`SETTLE_S` and still there."""
        now = time.monotonic()
        return sum(now - client.connected_at >= SETTLE_S for client in self._clients)

    def accept(self, timeout_s: float = 0.0) -> None:
        """Take every client waiting to connect, read and flush the others, waiting up to ``timeout_s``."""
        self.service(timeout_s)

    def service(self, timeout_s: float = 0.0) -> None:
        """Wait up to ``timeout_s`` for a connection, a client's bytes or room to send; handle all of them."""
        readers = [self._listener] + [client.sock for client in self._clients]
        writers = [client.sock for client in self._clients if client.queued]
        try:
            readable, writable, _ = select.select(readers, writers, [], max(timeout_s, 0.0))
        except InterruptedError:
            return
        readable, writable = set(readable), set(writable)
        if self._listener in readable:
            self._take_new()
        for client in list(self._clients):
            try:
                if client.sock in readable and not client.sock.recv(1 << 16):
                    raise ConnectionResetError  # closed by the client
                if client.sock in writable:
                    client.flush()
            except OSError:
                self._drop(client)
        self._drop_stalled()

    def _take_new(self) -> None:
        while True:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):  # no more waiting
                return
            except OSError:  # the connection went away before it was taken
                continue
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = _Client(sock)
            client.push(self._header)
            self._clients.append(client)
            self._send_now(client)

    def send_events(self, events) -> None:
        """One packet of ``events`` to every client (clients that connected since the last call included)."""
        self.service()
        packet = event_packet(events)
        for client in list(self._clients):
            client.push(packet)
            self._send_now(client)
        self._drop_stalled()

    def _send_now(self, client: _Client) -> None:
        try:
            client.flush()
        except OSError:
            self._drop(client)

    def _drop_stalled(self) -> None:
        now = time.monotonic()
        for client in [c for c in self._clients if c.stalled(now)]:
            self._drop(client, abort=True)

    def _drop(self, client: _Client, abort: bool = False) -> None:
        self._clients.remove(client)
        self.dropped += 1
        _close(client.sock, abort)

    def close(self, abort: bool = False) -> None:
        """End every client's stream and stop listening: an orderly close once what is queued has
        gone (within :data:`CLOSE_FLUSH_S`), or with ``abort`` a reset at once."""
        deadline = time.monotonic() + CLOSE_FLUSH_S
        while not abort and any(client.queued for client in self._clients) and time.monotonic() < deadline:
            self.service(min(0.05, deadline - time.monotonic()))
        for client in self._clients:
            _close(client.sock, abort or client.queued > 0)  # what is left unsent: a cut stream, not an end
        self._clients = []
        self._listener.close()


def _close(sock: socket.socket, abort: bool) -> None:
    try:
        if abort:  # linger 0: the close sends a reset instead of an orderly end
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        else:
            sock.shutdown(socket.SHUT_WR)
    except OSError:
        pass
    sock.close()
