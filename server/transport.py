"""The API's connections, bounded: what uvicorn's HTTP protocol leaves open.

uvicorn times out an idle keep-alive connection, but not a request whose
headers never end, nor a body that stops half way, and it counts connections
only once a request's headers are complete. A client could so hold any
number of connections (and file descriptors) with half-sent requests, until
accept() fails and nothing, the e-stop included, gets in. `GuardedHttpTools`
(uvicorn's httptools protocol, with these bounds added):

- a request's headers must be complete within `header_timeout_s` of its first
  byte (or of the connection's start); else the connection is closed;
- a request body must keep coming: `idle_timeout_s` without a byte of it and
  the connection is closed (between requests, uvicorn's keep-alive timeout,
  set to the same, closes it);
- at most `max_connections` are open at once: a connection beyond is
  answered 503 (a problem body, `Retry-After`) and closed at once.

`quiet_accept_errors` rate-limits what the event loop logs when accept()
fails (one line per kind every `ACCEPT_LOG_EVERY_S`, with the count
suppressed), so running out of descriptors cannot flood the disk with
tracebacks; `raise_fd_limit` lifts the process's soft descriptor limit to its
hard one so that the bounds above, not the limit, are what holds."""

from __future__ import annotations

import asyncio
import json
import logging
import resource
import time
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from server.errors import TYPE_BASE

log = logging.getLogger("workcell.server")

#: the protocol's hooks this module extends: if uvicorn renames one, fail here, not silently unguarded
HOOKS = ("connection_made", "connection_lost", "data_received", "on_message_begin", "on_headers_complete",
         "on_body", "on_message_complete")
_missing = [h for h in HOOKS if not callable(getattr(HttpToolsProtocol, h, None))]
if _missing:
    raise ImportError(f"uvicorn's HttpToolsProtocol lacks {', '.join(_missing)}: server/transport.py needs them")

ACCEPT_LOG_EVERY_S = 10.0
RETRY_AFTER_S = 2
#: descriptors kept for everything but the API's connections (recordings, the viewer, the stop line, workers)
FD_RESERVE = 256


def _refusal() -> bytes:
    body = json.dumps({"type": TYPE_BASE + "overloaded", "title": "Too many at once", "status": 503,
                       "detail": "the server has as many connections open as it serves at once; try again "
                                 "shortly (the e-stop's own line, --estop-port, is not held by them)"}).encode()
    head = (f"HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/problem+json\r\n"
            f"retry-after: {RETRY_AFTER_S}\r\ncontent-length: {len(body)}\r\nconnection: close\r\n\r\n")
    return head.encode() + body


REFUSAL = _refusal()


class GuardedHttpTools(HttpToolsProtocol):
    """uvicorn's httptools protocol with a header timeout, a body idle timeout and a
    connection limit (the class attributes; `protocol_class` sets them)."""

    header_timeout_s = 10.0
    idle_timeout_s = 10.0
    max_connections = 4096

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        self._timer: asyncio.TimerHandle | None = None
        self._refused = False
        super().connection_made(transport)
        if len(self.connections) > self.max_connections:
            self._refused = True
            transport.write(REFUSAL)
            transport.close()
            return
        self._arm(self.header_timeout_s)

    def _arm(self, seconds: float) -> None:
        self._disarm()
        self._timer = self.loop.call_later(seconds, self._expired)

    def _disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _expired(self) -> None:
        self._timer = None
        if not self.transport.is_closing():
            self.transport.close()

    def data_received(self, data: bytes) -> None:
        if not self._refused:
            super().data_received(data)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        if self._timer is None:  # a later request on a kept-alive connection: its headers are timed too
            self._arm(self.header_timeout_s)

    def on_headers_complete(self) -> None:
        self._disarm()
        has_body = any(k == b"transfer-encoding" or (k == b"content-length" and v.strip() not in (b"", b"0"))
                       for k, v in self.headers)
        super().on_headers_complete()
        if has_body:
            self._arm(self.idle_timeout_s)

    def on_body(self, body: bytes) -> None:
        super().on_body(body)
        if self._timer is not None:
            self._arm(self.idle_timeout_s)

    def on_message_complete(self) -> None:
        self._disarm()
        super().on_message_complete()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)


def protocol_class(header_timeout_s: float, idle_timeout_s: float, max_connections: int) -> type[GuardedHttpTools]:
    return type("GuardedHttpTools", (GuardedHttpTools,), {
        "header_timeout_s": header_timeout_s, "idle_timeout_s": idle_timeout_s, "max_connections": max_connections})


class AcceptErrorLog:
    """An event loop exception handler that passes each kind of message on at most
    once every `every_s`, saying how many of it it held back meanwhile."""

    def __init__(self, every_s: float = ACCEPT_LOG_EVERY_S, clock=time.monotonic):
        self.every_s, self.clock = every_s, clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def __call__(self, loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        message = str(context.get("message", ""))
        if not message.startswith("socket.accept()"):
            return loop.default_exception_handler(context)
        now = self.clock()
        if now - self._last.get(message, -1e18) < self.every_s:
            self._held[message] = self._held.get(message, 0) + 1
            return None
        held = self._held.pop(message, 0)
        self._last[message] = now
        exc = context.get("exception")
        log.error("%s: %s%s", message, exc, f" ({held} more like it in the last {self.every_s:g} s)" if held else "")
        return None


def quiet_accept_errors(loop: asyncio.AbstractEventLoop) -> None:
    loop.set_exception_handler(AcceptErrorLog())


def raise_fd_limit(wanted: int) -> int:
    """Lift the soft limit on open descriptors towards `wanted` (not past the hard
    limit); the soft limit it leaves."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    target = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
    if soft != resource.RLIM_INFINITY and soft < target:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
            soft = target
        except (ValueError, OSError) as err:
            log.warning("could not raise the open-file limit to %d: %s", target, err)
    return soft
