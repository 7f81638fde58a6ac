"""The HTTP edge: what uvicorn is run with so that a client cannot hold the server by its
connections, before any request reaches the application.

uvicorn's own settings do most of it: its h11 protocol (chosen explicitly: httptools, if
installed, would ignore the bound) with ``h11_max_incomplete_event_size`` bounds a request's
head, and ``timeout_keep_alive`` closes a kept-alive connection idle between requests. What
uvicorn has no setting for is in :class:`EdgeProtocol`, a small subclass of its h11 protocol:

- the answer to an over-long head is 431 (uvicorn answers every refused head 400);
- a deadline for a request's head: a connection that sends nothing after opening, or does not
  finish a head it began within ``head_timeout_s``, is closed (408 when it had sent part of a
  head), whatever the keep-alive;
- a deadline for a request's body: a body not received whole within ``body_timeout_s`` of the
  end of its head (a client that stalls, or trickles it) is answered 408 and its connection
  closed; the time the server itself stops reading (uvicorn's flow control, while the
  application has not taken what came) does not count against the client;
- a bound on open connections: past ``max_connections``, the connection that has waited longest
  for a head is closed to make room (the newcomer if none is waiting), so that slow or idle
  sockets never exhaust the process's file descriptors.
"""

from __future__ import annotations

import asyncio
import logging
import resource
import time
from collections.abc import Callable
from typing import Any

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

log = logging.getLogger("tomoscope.api")

DESCRIPTOR_MARGIN = 128
"""File descriptors kept for what is not a client connection (database files, the state
folder, the engine's threads, logging)."""


def connection_bound(wanted: int) -> int:
    """``wanted``, lowered to what the process's descriptor limit leaves after a margin."""
    try:
        soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    except (OSError, ValueError):  # pragma: no cover - not on a POSIX system
        return wanted
    if soft == resource.RLIM_INFINITY:
        return wanted
    return max(16, min(wanted, int(soft) - DESCRIPTOR_MARGIN))


class Deadline:
    """One deadline of a connection: armed (a second arm while it runs changes nothing),
    disarmed, or expired, when ``expired`` is called once."""

    def __init__(self, loop: asyncio.AbstractEventLoop, seconds: float,
                 expired: Callable[[], None]) -> None:
        self._loop, self._seconds, self._expired = loop, seconds, expired
        self._handle: asyncio.TimerHandle | None = None

    def arm(self, seconds: float | None = None) -> None:
        if self._handle is None:
            delay = self._seconds if seconds is None else seconds
            self._handle = self._loop.call_later(delay, self._expire)

    def disarm(self) -> None:
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None

    def _expire(self) -> None:
        self._handle = None
        self._expired()


class EdgeProtocol(H11Protocol):
    """uvicorn's h11 protocol with head and body deadlines, a connection bound and 431 for a
    head over the bound (see the module docstring). Configured by :func:`edge_protocol`."""

    head_timeout_s: float = 10.0
    body_timeout_s: float = 120.0
    max_connections: int = 1000
    max_head_bytes: int = 32 * 1024

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._head = Deadline(self.loop, self.head_timeout_s, self._head_timed_out)
        self._body = Deadline(self.loop, self.body_timeout_s, self._body_timed_out)
        self._waiting_since: float | None = time.monotonic()
        self._head.arm()
        self._make_room()

    # -- the head deadline -----------------------------------------------------------------------
    def data_received(self, data: bytes) -> None:
        if self.conn.their_state is h11.IDLE:
            self._head.arm()  # a head begins (after a response: the next request's)
            # h11 bounds only a head still incomplete: one that arrives whole in a chunk is
            # measured here (what is buffered is at most the bound, so the copy is cheap)
            pending = self.conn.trailing_data[0] + data
            end = pending.find(b"\r\n\r\n")
            if (len(pending) if end < 0 else end + 4) > self.max_head_bytes:
                self._refuse_head()
                return
        super().data_received(data)
        if self.conn.their_state is not h11.IDLE:
            self._head.disarm()
            self._waiting_since = None
        if self.conn.their_state is h11.SEND_BODY:
            self._body.arm()
        else:
            self._body.disarm()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if self.conn.their_state is h11.IDLE:
            # waiting for the next request: uvicorn's keep-alive timer bounds the idle time,
            # the head timer starts again with the next head's first byte
            self._head.disarm()
            self._waiting_since = time.monotonic()

    def connection_lost(self, exc: Exception | None) -> None:
        self._head.disarm()
        self._body.disarm()
        super().connection_lost(exc)

    def _head_timed_out(self) -> None:
        if self.transport.is_closing() or self.conn.their_state is not h11.IDLE:
            return
        if self.conn.trailing_data[0]:
            # part of a head came: say why the connection closes
            _close_with(self.transport, 408, "Request Timeout",
                        f"request head not received within {self.head_timeout_s:g} s")
        else:
            self.transport.close()

    # -- the body deadline -----------------------------------------------------------------------
    def _body_timed_out(self) -> None:
        if self.transport.is_closing() or self.conn.their_state is not h11.SEND_BODY:
            return
        if self.flow is not None and self.flow.read_paused:
            # the server stopped reading (the application has not taken what came): that time
            # is not the client's; look again a moment later
            self._body.arm(min(1.0, self.body_timeout_s))
            return
        log.warning("request body not received within %g s from %s: 408", self.body_timeout_s,
                    self.client[0] if self.client else "?")
        if self.cycle is not None and self.cycle.response_started:
            self.transport.close()  # an answer is under way: it cannot be replaced
            return
        _close_with(self.transport, 408, "Request Timeout",
                    f"request body not received within {self.body_timeout_s:g} s")

    # -- the connection bound --------------------------------------------------------------------
    def _make_room(self) -> None:
        open_ = [c for c in self.connections
                 if isinstance(c, EdgeProtocol) and not c.transport.is_closing()]
        if len(open_) <= self.max_connections:
            return
        waiting = [c for c in open_ if c is not self and c._waiting_since is not None]
        victim = min(waiting, key=lambda c: c._waiting_since or 0.0) if waiting else self
        victim.transport.close()

    # -- 431 ---------------------------------------------------------------------------------------
    def send_400_response(self, msg: str) -> None:
        if len(self.conn.trailing_data[0]) > self.max_head_bytes:
            self._refuse_head()  # h11's own bound on an incomplete head
            return
        super().send_400_response(msg)

    def _refuse_head(self) -> None:
        if self.transport.is_closing():
            return
        log.warning("request head larger than %d bytes from %s: 431", self.max_head_bytes,
                    self.client[0] if self.client else "?")
        _close_with(self.transport, 431, "Request Header Fields Too Large",
                    f"request head larger than {self.max_head_bytes} bytes")


def _close_with(transport: asyncio.Transport, status: int, reason: str, text: str) -> None:
    """A last answer written as it is (no request was parsed, so h11 has none to answer) and
    the connection closed."""
    body = (text + "\n").encode()
    transport.write(f"HTTP/1.1 {status} {reason}\r\ncontent-type: text/plain; charset=utf-8\r\n"
                    f"connection: close\r\ncontent-length: {len(body)}\r\n\r\n".encode() + body)
    transport.close()


def edge_protocol(head_timeout_s: float, max_connections: int, max_head_bytes: int,
                  body_timeout_s: float = EdgeProtocol.body_timeout_s) -> type[EdgeProtocol]:
    """An :class:`EdgeProtocol` class with these bounds (uvicorn instantiates it per
    connection; the class carries the configuration)."""
    attrs: dict[str, Any] = {"head_timeout_s": float(head_timeout_s),
                             "body_timeout_s": float(body_timeout_s),
                             "max_connections": connection_bound(max_connections),
                             "max_head_bytes": int(max_head_bytes)}
    return type("TomoscopeEdgeProtocol", (EdgeProtocol,), attrs)
