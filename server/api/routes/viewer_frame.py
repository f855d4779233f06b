"""GET /viewer/: viser's own client page, served by this server with one script
added (web_static/viewer-frame.js), so the 3D view embedded in the console
keeps the console's shortcuts: Escape inside the view engages the e-stop, as
it does anywhere else on the console. The page connects to the viser server
named by its `?websocket=` parameter (viser's own), as viser serves it.

The page runs on this server's origin, so it connects only to this server's own
viewers (the live cell's, the playback's): any other `websocket` is refused, and
a Content-Security-Policy keeps its connections to those. Otherwise a link could
point the page at a foreign viser server whose HTML would run with the
console's origin.

Not part of the API (no schema): it is the console's frame."""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path
from urllib.parse import urlsplit

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse

from server.api.guard import _hostname
from server.errors import ViewerMissing
from server.settings import is_loopback

router = APIRouter(include_in_schema=False)

#: added to the page's head: the console's key handler inside the frame
SCRIPT = b'<script src="/viewer-frame.js"></script>'


@lru_cache(maxsize=1)
def _page() -> bytes:
    spec = importlib.util.find_spec("viser")
    if spec is None or not spec.submodule_search_locations:
        raise ViewerMissing("the 3D viewer (viser) is not installed")
    index = Path(next(iter(spec.submodule_search_locations))) / "client" / "build" / "index.html"
    if not index.is_file():
        raise ViewerMissing(f"viser's client page is missing ({index})")
    html = index.read_bytes()
    head = html.find(b"<head>")
    if head < 0:
        raise ViewerMissing("viser's client page has no <head>")
    at = head + len(b"<head>")
    return html[:at] + SCRIPT + html[at:]  # first in the head: before viser's own handlers exist


def _own_viewer_ports(request: Request) -> set[int]:
    state = request.app.state
    urls = [getattr(getattr(state, "view", None), "url", None)]
    playback = getattr(state, "playback", None)
    if playback is not None:
        urls.append(playback.state(detail=False).get("viewer_url"))
    return {urlsplit(u).port for u in urls if u}


@router.get("/viewer/", response_class=HTMLResponse)
async def viewer_frame(request: Request, websocket: str) -> HTMLResponse:
    ws = urlsplit(websocket)
    ports = _own_viewer_ports(request)
    host = _hostname(request.headers.get("host") or "")
    name = (ws.hostname or "").lower()
    if ws.scheme not in ("ws", "wss") or ws.port not in ports or not (name == host or is_loopback(name)):
        raise ValueError(f"websocket {websocket!r} is not one of this server's 3D viewers "
                         f"(ports {sorted(ports) or 'none running'})")
    if set(request.query_params) - {"websocket", "fixedDpr"}:
        raise ValueError("the viewer page takes only websocket and fixedDpr")
    hosts = [f"[{h}]" if ":" in h else h for h in dict.fromkeys((name, host))]  # (an IPv6 address in brackets)
    sources = " ".join(f"ws://{h}:{p} wss://{h}:{p}" for p in sorted(ports) for h in hosts)
    return HTMLResponse(_page(), headers={"Cache-Control": "no-cache",
                                          "Content-Security-Policy": f"connect-src 'self' data: blob: {sources}"})
