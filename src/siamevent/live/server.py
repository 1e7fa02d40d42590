"""A DV network event-stream server on plain sockets: what ``dv.io.NetworkWriter`` does, without its busy core.

dv-processing's ``NetworkWriter`` keeps one core busy at any event rate, even with no
client (1.79 CPU s over 2 s, docs/performance.md), which on a small machine takes a
core from the tracker it serves. This server sends the same bytes
(:mod:`siamevent.live.dv_protocol`) from the caller's thread and sleeps in ``select``
between packets, so it costs CPU only for what it sends.

Every client gets the ``IOHeader`` when it connects, then each later packet. A client
that goes away, or does not take a packet within :data:`SEND_TIMEOUT_S`, is dropped; the
others go on. :meth:`EventStreamServer.close` ends every client's stream with an
orderly TCP close, which its ``NetworkReader`` sees as the end of the stream.
"""

from __future__ import annotations

import select
import socket

from siamevent.live.dv_protocol import event_packet, io_header

#: how long one client may take to accept a packet before it is dropped
SEND_TIMEOUT_S = 5.0


class EventStreamServer:
    """Listen on ``host:port`` and serve one ``width`` x ``height`` event stream to every client.

    Raises :class:`OSError` when it cannot listen (the caller words the error).
    """

    def __init__(self, host: str, port: int, width: int, height: int, *, source: str):
        self._header = io_header(width, height, source=source)
        self._listener = socket.create_server((host, int(port)))
        self._listener.setblocking(False)
        self._clients: list[socket.socket] = []
        self.dropped = 0

    @property
    def client_count(self) -> int:
        return len(self._clients)

    def accept(self, timeout_s: float = 0.0) -> None:
        """Take every client waiting to connect, waiting up to ``timeout_s`` for one."""
        ready, _, _ = select.select([self._listener], [], [], timeout_s)
        while ready:
            try:
                client, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):  # no more waiting
                return
            client.settimeout(SEND_TIMEOUT_S)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self._send(client, self._header):
                self._clients.append(client)

    def send_events(self, events) -> None:
        """One packet of ``events`` to every client (clients that connected since the last call included)."""
        self.accept()
        packet = event_packet(events)
        self._clients = [client for client in self._clients if self._send(client, packet)]

    def _send(self, client: socket.socket, data: bytes) -> bool:
        try:
            client.sendall(data)
            return True
        except OSError:  # gone, reset, or too slow (timeout)
            self.dropped += 1
            client.close()
            return False

    def close(self) -> None:
        """End every client's stream and stop listening."""
        for client in self._clients:
            try:
                client.shutdown(socket.SHUT_WR)
            except OSError:
                pass
            client.close()
        self._clients = []
        self._listener.close()
