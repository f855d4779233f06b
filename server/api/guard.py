"""The door of the API (an ASGI middleware, outermost): what Jupyter's server
does against other web pages and DNS rebinding.

- Host: a request whose Host header is not an allowed name is refused (403):
  the loopback names, the name the server listens on (`--host`) and those of
  `--allow-host`. A page on attacker.example that rebinds its name to
  127.0.0.1 sends `Host: attacker.example`.
- Origin: a state-changing request (POST, PUT, PATCH, DELETE) from a browser
  page of another origin is refused (403). A browser always sends Origin on
  such requests; a client without a browser sends none and passes.
- Content-Type: a POST with a body must be `application/json` (415): a form
  that another page submits ("simple" cross-site request) cannot be one.
- The e-stop (POST /api/estop) is the safe direction: anyone who reaches the
  server may stop the cell, with any Host, from any origin, with any or no body.
- Bodies larger than `max_body_bytes` are refused (413): by their Content-Length
  before they are read, a chunked one as soon as it passes the limit, so a huge
  upload cannot hold the server (or the e-stop) up.

Every refusal is an RFC 9457 problem body."""

from __future__ import annotations

from server.errors import problem
from server.origin import host_allowed, own_names, same_origin
from server.origin import hostname as _hostname  # noqa: F401 (server.api.routes.viewer_frame's)
from server.settings import Settings

from .problems import response

STATE_CHANGING = frozenset({"POST", "PUT", "PATCH", "DELETE"})
ESTOP = "/api/estop"
EVENT_STREAM = "/api/events"  # never ends: no HEAD by way of GET


def _headers_only(send):
    """A send that passes the response's start (status, headers) and drops its body."""
    async def wrapped(message):
        if message["type"] == "http.response.body":
            message = {**message, "body": b""}
        await send(message)
    return wrapped


class RequestGuard:
    def __init__(self, app, settings: Settings):
        self.app = app
        self.settings = settings
        self.names = own_names(settings.host, *settings.allow_hosts)

    def host_allowed(self, host: str) -> bool:
        return host_allowed(host, self.names)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        method, path = scope.get("method", "GET"), scope.get("path", "")
        refuse = self._refusal(headers, method, path)
        if refuse is not None:
            status, kind, title, detail = refuse
            return await response(problem(status, kind, title, detail, path))(scope, receive, send)
        if method in STATE_CHANGING and "content-length" not in headers and path != ESTOP:
            receive = await self._buffered(receive)  # a chunked body: count it whole first
            if receive is None:
                return await response(problem(*self._too_large(), path))(scope, self._drained, send)
        if method == "HEAD" and path != EVENT_STREAM:  # a GET without its body
            scope, send = {**scope, "method": "GET"}, _headers_only(send)
        return await self.app(scope, receive, send)

    def _refusal(self, headers: dict[str, str], method: str, path: str) -> tuple[int, str, str, str] | None:
        if method == "POST" and path == ESTOP:
            return None  # the safe direction: any Host, any Origin, any body
        host = headers.get("host", "")
        if not self.host_allowed(host):
            return (403, "host-not-allowed", "Host not allowed",
                    f"Host {host!r} is not a name this server answers to (loopback names, the --host "
                    "address, and --allow-host names)")
        if method not in STATE_CHANGING:
            return None
        origin = headers.get("origin")
        if origin is not None and not self._same_origin(origin, host):
            return (403, "cross-origin", "Cross-origin request refused",
                    f"a {method} from the page of {origin!r} may not change this cell; only this server's "
                    "own console (and clients without a browser) may")
        size = headers.get("content-length")
        if size is not None and (not size.isdigit() or int(size) > self.settings.max_body_bytes):
            return self._too_large()
        has_body = (size is not None and size != "0") or "transfer-encoding" in headers
        ctype = headers.get("content-type", "").split(";")[0].strip().lower()
        if method == "POST" and has_body and ctype != "application/json":
            return (415, "unsupported-media-type", "Unsupported media type",
                    f"a request body must be application/json, not {ctype or 'untyped'!r}")
        return None

    def _too_large(self) -> tuple[int, str, str, str]:
        return (413, "body-too-large", "Request body too large",
                f"request bodies are limited to {self.settings.max_body_bytes} bytes")

    def _same_origin(self, origin: str, host: str) -> bool:
        return same_origin(origin, host, self.settings.allow_origins)

    async def _buffered(self, receive):
        """Read a body without a Content-Length whole (it may be at most
        max_body_bytes): a receive that replays it, or None beyond the limit."""
        limit, messages, seen = self.settings.max_body_bytes, [], 0
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":
                break
            seen += len(message.get("body", b""))
            if seen > limit:
                return None
            if not message.get("more_body", False):
                break

        async def replay():
            return messages.pop(0) if messages else await receive()
        return replay

    @staticmethod
    async def _drained():
        return {"type": "http.disconnect"}
