"""The e-stop's priority path: one function that engages the stop, and a line of
its own that no load on the API can hold up.

`StopPath.engage(caller)` is the only way the e-stop engages: it latches the
stop and cuts the running motion (`CellHost.engage_estop`), cancels the cell
jobs still waiting (`JobRunner.estop`), then puts the `command` and `estop`
events on the stream. It is thread-safe and waits for nothing the cell's
worker or the event loop holds for long: the main API's `POST /api/estop`
calls it on the event loop, the stop line calls it from its own thread.

`StopLine` is that line: a small HTTP/1.1 listener on its own port
(`--estop-port`), served by its own threads, not by the event loop. A client
that saturates the main listener (idle connections, big bodies, slow reads,
event streams, a sweep being checked) has no hold on it. It answers:

    POST /api/estop       engage (no token, any Host, any Origin, any body: the safe direction)
    GET  /api/estop       {"engaged": ...}

and nothing else (404 / 405 as problem bodies). Each request must be whole
within `TIMEOUT_S` (a watchdog cuts one that trickles in, or a kept-alive
connection idle that long); at most `MAX_HANDLERS` are served at once,
more are answered 503 at once and closed, so a flood on this port cannot
exhaust the process either. Releasing the stop is not here: it needs the
token, on the main API.
"""

from __future__ import annotations

import json
import logging
import socket
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from server.hosting.bus import EventBus
from server.hosting.host import CellHost

log = logging.getLogger("workcell.estop")

ESTOP_PATH = "/api/estop"
TIMEOUT_S = 2.0
MAX_HANDLERS = 64
MAX_BODY_BYTES = 64 * 1024
PROBLEM = "application/problem+json"


class StopPath:
    """Engage the e-stop: the one path for every way in (the API, the stop line, OPC UA)."""

    def __init__(self, host: CellHost, cancel_waiting: Callable[[], list[str]], bus: EventBus):
        self.host, self.bus = host, bus
        self._cancel_waiting = cancel_waiting
        self._lock = threading.Lock()  # two stops at once: one after the other, each whole

    def engage(self, caller: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            self.host.engage_estop()  # first: the motion is cut now, whatever comes after
            cancelled = self._cancel_waiting()  # before any event is published: no waiting job starts meanwhile
            t_s = self.host.cell.t_s
            self.bus.publish({"type": "command", "t_s": t_s, "command": "estop", "command_id": None,
                              "job_id": None, "params": {}, "caller": caller})
            self.bus.publish({"type": "estop", "t_s": t_s, "engaged": True, "cancelled_jobs": cancelled})
        return {"engaged": True, "cancelled_jobs": cancelled}

    @property
    def engaged(self) -> bool:
        return self.host.estop_engaged


def _problem(status: int, kind: str, title: str, detail: str, path: str) -> dict[str, Any]:
    return {"type": f"/problems/{kind}", "title": title, "status": status, "detail": detail, "instance": path}


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    protocol_version = "HTTP/1.1"
    timeout = TIMEOUT_S  # each read; the server's watchdog bounds the whole request too

    def handle_one_request(self) -> None:
        self.server.watch(self.connection)  # the request (line, headers, body) must be whole within TIMEOUT_S
        try:
            super().handle_one_request()
        finally:
            self.server.unwatch(self.connection)

    def log_message(self, format: str, *args) -> None:  # noqa: A002 (the base class's name)
        log.debug("stop line %s: " + format, self.client_address[0], *args)

    def _send(self, status: int, body: dict[str, Any], media: str = "application/json",
              headers: dict[str, str] | None = None) -> None:
        data = json.dumps(body, separators=(",", ":")).encode()
        self.send_response(status)
        self.send_header("Content-Type", media)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(data)

    def _route(self) -> bool:
        path = self.path.split("?", 1)[0]
        if path != ESTOP_PATH:
            self._send(404, _problem(404, "not-found", "Not found",
                                     f"the stop line answers only {ESTOP_PATH}; the API is on the main port", path),
                       PROBLEM)
            return False
        return True

    def _discard_body(self) -> bool:
        size = self.headers.get("Content-Length", "0").strip() or "0"
        if not size.isdigit() or int(size) > MAX_BODY_BYTES or "Transfer-Encoding" in self.headers:
            self.close_connection = True  # the body is not read: the connection cannot be reused
            return False
        if int(size):
            self.rfile.read(int(size))
        return True

    def do_POST(self) -> None:  # noqa: N802 (http.server's name)
        t0 = time.monotonic()
        self._discard_body()  # any body, or none: a stop is never refused for it
        if not self._route():
            return
        caller = {"host": self.client_address[0], "authenticated": False, "origin": self.headers.get("Origin"),
                  "user_agent": self.headers.get("User-Agent"), "via": "stop-line"}
        out = self.server.stop.engage(caller)
        self._send(200, {**out, "engaged_in_ms": round((time.monotonic() - t0) * 1e3, 3)})

    def do_GET(self) -> None:  # noqa: N802
        if self._route():
            self._send(200, {"engaged": self.server.stop.engaged, "cancelled_jobs": []})

    do_HEAD = do_GET

    def _not_allowed(self) -> None:
        if self._route():
            self.close_connection = True
            self._send(405, _problem(405, "method-not-allowed", "Method not allowed",
                                     f"{self.command} {ESTOP_PATH}: the stop line takes POST (engage) and GET",
                                     ESTOP_PATH), PROBLEM, {"Allow": "GET, HEAD, POST"})

    do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _not_allowed


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = 64

    def __init__(self, address: tuple[str, int], stop: StopPath):
        self.stop = stop
        self._slots = threading.BoundedSemaphore(MAX_HANDLERS)
        self._deadlines: dict[socket.socket, float] = {}
        self._watch_lock = threading.Lock()
        self.address_family = socket.AF_INET6 if ":" in address[0] else socket.AF_INET
        super().__init__(address, _Handler)
        threading.Thread(target=self._watchdog, name="workcell-stop-line-watchdog", daemon=True).start()

    def watch(self, sock: socket.socket) -> None:
        with self._watch_lock:
            self._deadlines[sock] = time.monotonic() + TIMEOUT_S

    def unwatch(self, sock: socket.socket) -> None:
        with self._watch_lock:
            self._deadlines.pop(sock, None)

    def _watchdog(self) -> None:
        """Cut a connection whose request is not whole by its deadline (one that
        trickles a byte a second would pass every read's timeout)."""
        while self.socket.fileno() != -1:
            time.sleep(TIMEOUT_S / 8)
            now = time.monotonic()
            with self._watch_lock:
                late = [s for s, t in self._deadlines.items() if t < now]
                for s in late:
                    del self._deadlines[s]
            for s in late:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

    def process_request(self, request, client_address) -> None:
        if not self._slots.acquire(blocking=False):  # full: say so at once, hold nothing
            try:
                request.sendall(b"HTTP/1.1 503 Service Unavailable\r\nRetry-After: 1\r\nContent-Length: 0\r\n"
                                b"Connection: close\r\n\r\n")
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._slots.release()
            raise

    def process_request_thread(self, request, client_address) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()

    def handle_error(self, request, client_address) -> None:  # a client that went away: not a server fault
        log.debug("stop line: a request from %s ended early", client_address[0], exc_info=True)


class StopLine:
    """The stop line's listener, in its own threads: `start()`, `port`, `close()`."""

    def __init__(self, stop: StopPath, host: str, port: int):
        self._server = _Server((host, port), stop)  # OSError (port in use) before anything starts
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.25},
                                        name="workcell-stop-line", daemon=True)

    @property
    def port(self) -> int:
        return self._server.server_address[1]

    def start(self) -> StopLine:
        self._thread.start()
        return self

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(2.0)
