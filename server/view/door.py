"""The 3D viewers' door: what the API's door (`server.api.guard`) does against
other web pages and DNS rebinding, for viser's own server (its websocket and
its page, one port), which has no token.

- Host: a request whose Host is not a name the viewer answers to is refused
  (403 at the handshake): the loopback names, the viewer's bind address, and,
  told the API's settings, `--host` and each `--allow-host` name.
- Origin: a browser always sends one with a websocket's handshake, and a
  websocket has no same-origin rule, so any page could otherwise read the
  scene and click the panel. Admitted: the viewer's own pages (Origin is the
  Host), the API's console (it embeds the view: an allowed name on the API's
  port), and each `--allow-origin`. A client without a browser sends no Origin
  and passes; `null` (a sandboxed page, a file) is refused.

Viser (1.1) has no hook for this: `guarded_server` starts a `viser.ViserServer`
while `websockets.asyncio.server.serve` is wrapped, so that viser's call of it
(in its server thread, before the constructor returns) gets our
`process_request` ahead of its own (which serves the page). If viser stops
calling it, the constructor raises (`DoorNotInstalled`) rather than serve an
open door; `tests/server/test_view_door.py` shows both.
"""

from __future__ import annotations

import http
import logging
import threading
from dataclasses import dataclass
from urllib.parse import urlsplit

import viser
import websockets.asyncio.server

from server.origin import host_allowed, own_names, same_origin

log = logging.getLogger("workcell.view")

_DEFAULT_PORT = {"http": 80, "https": 443, "ws": 80, "wss": 443}


class DoorNotInstalled(RuntimeError):
    """Viser no longer serves through `websockets.asyncio.server.serve`."""


@dataclass(frozen=True)
class ViewerDoor:
    """Who may use a viewer. `console_port`: the API's port (its console's pages
    embed the view); None admits a page under any allowed name on any port (a
    viewer started without the API's settings)."""

    names: frozenset[str]
    console_port: int | None = None
    allow_origins: tuple[str, ...] = ()

    @classmethod
    def for_viewer(cls, viewer_host: str) -> ViewerDoor:
        """A viewer on its own: the loopback names and its bind address; pages of those names."""
        return cls(own_names(viewer_host))

    @classmethod
    def from_settings(cls, settings) -> ViewerDoor:
        """The API's names and origins (server.settings.Settings) as well as the viewer's own."""
        return cls(own_names(settings.host, settings.viewer_host, *settings.allow_hosts),
                   settings.port or None, tuple(settings.allow_origins))

    def refusal(self, hosts: list[str], origins: list[str]) -> str | None:
        """Why a request with these Host and Origin headers is refused, or None."""
        if len(hosts) != 1 or not host_allowed(hosts[0], self.names):
            return (f"Host {', '.join(hosts) or '(none)'!r} is not a name this viewer answers to (loopback "
                    "names, the --host and --viewer-host addresses, and --allow-host names)")
        if not origins:
            return None  # a client without a browser
        if len(origins) == 1 and self._origin_allowed(origins[0], hosts[0]):
            return None
        return (f"a page of {', '.join(origins)!r} may not use this viewer; only its own pages, the "
                "console's, and --allow-origin ones may")

    def _origin_allowed(self, origin: str, host: str) -> bool:
        if same_origin(origin, host, self.allow_origins):
            return True  # the viewer's own page, or an --allow-origin
        o = urlsplit(origin)
        try:
            port = o.port or _DEFAULT_PORT.get(o.scheme)
        except ValueError:
            return False
        return (bool(o.hostname) and host_allowed(o.hostname, self.names)
                and (self.console_port is None or port == self.console_port))


def process_request(door: ViewerDoor, inner=None):
    """A websockets `process_request`: 403 for a refused request, else `inner`'s answer."""
    def check(connection, request):
        why = door.refusal(request.headers.get_all("Host"), request.headers.get_all("Origin"))
        if why is not None:
            log.info("viewer: refused %s: %s", request.path, why)
            return connection.respond(http.HTTPStatus.FORBIDDEN, why + "\n")
        return None if inner is None else inner(connection, request)
    return check


_serving = threading.Lock()  # one guarded construction at a time: the wrap is module-wide while it lasts


def guarded_server(host: str, port: int, door: ViewerDoor) -> viser.ViserServer:
    """A started `viser.ViserServer` on (host, port) whose every request passes `door` first."""
    real = websockets.asyncio.server.serve
    calls = []

    def serve(handler, *args, **kwargs):
        calls.append(handler)
        kwargs["process_request"] = process_request(door, kwargs.get("process_request"))
        return real(handler, *args, **kwargs)

    with _serving:
        websockets.asyncio.server.serve = serve
        try:
            server = viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            websockets.asyncio.server.serve = real
    if not calls:
        server.stop()
        raise DoorNotInstalled(f"viser {viser.__version__} did not start its server through "
                               "websockets.asyncio.server.serve: the viewer's Host and Origin checks "
                               "cannot be installed, so it does not start")
    return server


__all__ = ["DoorNotInstalled", "ViewerDoor", "guarded_server", "process_request"]
