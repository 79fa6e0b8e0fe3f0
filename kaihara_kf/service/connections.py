"""Connection guards a public socket needs, around whatever HTTP protocol uvicorn runs.

uvicorn times out a keep-alive connection only after an answer: a connection that never
sends a byte, or sends its request head one byte at a time, is held forever, and its
``limit_concurrency`` counts such idle connections against the limit. These guards add,
using only asyncio's public protocol/transport interface (no uvicorn internals):

* a **head deadline**: a complete request head must arrive within ``header_timeout_s``
  of the connection opening (or of its previous answer); past it the connection is
  closed, with a one-line JSON 408 if part of a head arrived;
* a **connection cap**: when a new connection would exceed ``max_connections``, the
  oldest *idle* ones (no request in flight) are closed, so idle sockets delay nobody;
* **JSON protocol answers**: what the HTTP protocol answers on its own while no request
  is with the app (malformed HTTP: 400) is replaced by ``{"error", "detail", "request_id"}``.

How it fits: :func:`.server.serve` runs uvicorn's documented ``Server.serve()`` on an
event loop from :meth:`ConnectionGuard.new_loop`, whose ``create_server`` puts a
:class:`_GuardedConnection` between each transport and uvicorn's protocol. The app's
outer layer (:class:`.middleware.RequestContext`) tells the guard when a request is with
the app (:meth:`ConnectionGuard.begin`), matched by the ASGI ``client`` address, which
is the socket's peer (uvicorn's proxy-header rewriting is off; see ``server``).
"""

from __future__ import annotations

import asyncio
import json
import time
import uuid
from typing import Any, cast

__all__ = ["ConnectionGuard", "json_answer"]

_REASONS = {400: "Bad Request", 408: "Request Timeout", 413: "Content Too Large",
            431: "Request Header Fields Too Large",
            500: "Internal Server Error", 503: "Service Unavailable"}
_PROTOCOL_DETAIL = {
    400: ("bad_request", "the request is not valid HTTP/1.1 (request line or headers malformed, or a head over 64 kB)"),
    500: ("internal_error", "the server failed before answering (a bug; please report it)"),
    503: ("busy", "the server cannot take this request now; retry later"),
}


def json_answer(status: int, error: str, detail: str) -> bytes:
    """A whole HTTP/1.1 answer with a JSON error body that closes the connection."""
    rid = uuid.uuid4().hex
    body = json.dumps({"error": error, "detail": detail, "request_id": rid}).encode()
    head = (f"HTTP/1.1 {status} {_REASONS.get(status, 'Error')}\r\ncontent-type: application/json\r\n"
            f"content-length: {len(body)}\r\nx-request-id: {rid}\r\nconnection: close\r\n\r\n")
    return head.encode("ascii") + body


def _peer(transport) -> tuple[str, int] | None:
    """The peer as ASGI servers report it in ``scope["client"]``: (host, port)."""
    sock = transport.get_extra_info("socket")
    try:
        info = sock.getpeername() if sock is not None else transport.get_extra_info("peername")
    except OSError:
        return None
    if isinstance(info, (tuple, list)) and len(info) >= 2:
        return str(info[0]), int(info[1])
    return None


class ConnectionGuard:
    """The guards of one server: open connections by peer, and what was closed why."""

    def __init__(self, header_timeout_s: float, max_connections: int):
        self.header_timeout_s = float(header_timeout_s)
        self.max_connections = int(max_connections)
        self.open: dict[tuple[str, int], _GuardedConnection] = {}
        #: Connections closed by the cap or the head deadline (``/metrics`` reads it).
        self.closed = {"cap": 0, "head_timeout": 0}

    def new_loop(self) -> asyncio.AbstractEventLoop:
        """An event loop whose servers guard every connection (a ``loop_factory``)."""
        loop = _GuardedLoop()
        loop.guard = self
        return loop

    def begin(self, client) -> _GuardedConnection | None:
        """A request on the connection from ``client`` is with the app; call ``.done()`` after."""
        if not client:
            return None
        conn = self.open.get((str(client[0]), int(client[1])))
        if conn is not None:
            conn.in_flight += 1
            conn.cancel_timer()
        return conn

    def _shed(self, newcomer: _GuardedConnection) -> None:
        """Over the cap: close the oldest idle connections, down to a quarter below the cap.

        The headroom matters under a flood: asyncio accepts a whole batch of connections
        before their ``connection_made`` runs, and when that batch hits the descriptor
        limit it stops accepting for a second. Shedding one per newcomer kept the server
        at the limit, so a flood of a thousand sockets cost ten such pauses.
        """
        idle = sorted((c for c in self.open.values() if c is not newcomer and c.idle()), key=lambda c: c.last_active)
        if idle:
            excess = len(self.open) - (self.max_connections - self.max_connections // 4)
            for conn in idle[:max(1, excess)]:
                conn.transport.close()
            self.closed["cap"] += min(len(idle), max(1, excess))
            return
        self.closed["cap"] += 1
        # Every other connection has a request in flight: this newcomer is the one to go.
        newcomer.answer(503, "busy", f"the server holds {len(self.open) - 1} busy connections, its limit; retry later")


class _GuardedLoop(asyncio.SelectorEventLoop):
    guard: ConnectionGuard

    async def create_server(self, protocol_factory, *args, **kwargs):
        guard = self.guard
        if kwargs.get("ssl") is not None:
            # A TLS handshake is part of "arriving": bound it like the head.
            kwargs.setdefault("ssl_handshake_timeout", max(1.0, guard.header_timeout_s))
        return await super().create_server(lambda: _GuardedConnection(guard, protocol_factory()), *args, **kwargs)


class _GuardedConnection(asyncio.Protocol):
    """Sits between a transport and the HTTP protocol: forwards everything, adds the guards."""

    def __init__(self, guard: ConnectionGuard, inner: asyncio.Protocol):
        self.guard, self.inner = guard, inner
        self.transport: Any = None
        self.key: tuple[str, int] | None = None
        self.in_flight = 0
        self.last_active = time.monotonic()
        self._timer: asyncio.TimerHandle | None = None
        self._received = 0  # bytes since the connection opened or its last answer
        self._head_seen = False  # ... and whether they hold a whole head
        self._tail = b""
        self._answered = False  # the guard answered: the protocol's own writes are dropped

    # --- asyncio.Protocol ------------------------------------------------------------

    def connection_made(self, transport) -> None:
        self.transport = transport
        self.key = _peer(transport)
        if self.key is not None:
            self.guard.open[self.key] = self
        self.inner.connection_made(cast(asyncio.BaseTransport, _InnerTransport(transport, self)))
        self._arm_timer()
        if len(self.guard.open) > self.guard.max_connections:
            self.guard._shed(self)

    def data_received(self, data: bytes) -> None:
        self.last_active = time.monotonic()
        self._received += len(data)
        if not self._head_seen:
            window = self._tail + data
            self._head_seen = b"\r\n\r\n" in window
            self._tail = window[-3:]
        self.inner.data_received(data)

    def eof_received(self):
        return self.inner.eof_received()

    def connection_lost(self, exc) -> None:
        self.cancel_timer()
        if self.key is not None and self.guard.open.get(self.key) is self:
            del self.guard.open[self.key]
        self.inner.connection_lost(exc)

    def pause_writing(self) -> None:
        self.inner.pause_writing()

    def resume_writing(self) -> None:
        self.inner.resume_writing()

    # --- the guards --------------------------------------------------------------------

    def done(self) -> None:
        """The app finished a request on this connection."""
        self.in_flight = max(0, self.in_flight - 1)
        self.last_active = time.monotonic()
        if self.in_flight == 0:
            self._received, self._head_seen, self._tail = 0, False, b""
            if self.transport is not None and not self.transport.is_closing():
                self._arm_timer()

    def idle(self) -> bool:
        return self.in_flight == 0 and not self._head_seen and not self.transport.is_closing()

    def cancel_timer(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _arm_timer(self) -> None:
        self.cancel_timer()
        loop = asyncio.get_running_loop()
        self._timer = loop.call_later(self.guard.header_timeout_s, self._head_timeout)

    def _head_timeout(self) -> None:
        self._timer = None
        if self.transport.is_closing() or self.in_flight:
            return  # a request is with the app: its upload and job have their own limits
        if self._head_seen:
            self._arm_timer()  # a whole head arrived this instant; the app is about to start
            return
        self.guard.closed["head_timeout"] += 1
        if self._received:
            self.answer(408, "header_timeout",
                        f"the request head did not arrive within {self.guard.header_timeout_s:g} s; send it whole")
        else:
            self.transport.close()

    def answer(self, status: int, error: str, detail: str) -> None:
        """Answer with a JSON error and close; the protocol's own answer, if any, is dropped."""
        if not self._answered and not self.transport.is_closing():
            self.transport.write(json_answer(status, error, detail))
        self._answered = True
        self.transport.close()


class _InnerTransport:
    """The transport as the HTTP protocol sees it: writes pass, except the protocol's own answers.

    An answer written while no request is with the app is the protocol speaking for
    itself (malformed HTTP, a head over the size limit); it becomes a JSON one.
    """

    def __init__(self, transport, conn: _GuardedConnection):
        self._transport, self._conn = transport, conn

    def write(self, data) -> None:
        conn = self._conn
        if conn._answered:
            return
        if conn.in_flight == 0 and bytes(data[:5]) == b"HTTP/":
            status = _status_of(bytes(data[:16]))
            error, detail = _PROTOCOL_DETAIL.get(status, ("bad_request", _PROTOCOL_DETAIL[400][1]))
            conn.answer(status if status in _REASONS else 400, error, detail)
            return
        self._transport.write(data)

    def writelines(self, chunks) -> None:
        for chunk in chunks:
            self.write(chunk)

    def __getattr__(self, name):
        return getattr(self._transport, name)


def _status_of(head: bytes) -> int:
    parts = head.split(b" ", 2)
    try:
        return int(parts[1])
    except (IndexError, ValueError):
        return 400
