"""GET /viewer/: viser's own client page, served by this server with one script
added (web_static/viewer-frame.js), so the 3D view embedded in the console
keeps the console's shortcuts: Escape inside the view engages the e-stop, as
it does anywhere else on the console. The page connects to the viser server
named by its `?websocket=` parameter (viser's own), as viser serves it.

Not part of the API (no schema): it is the console's frame."""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from server.errors import ViewerMissing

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


@router.get("/viewer/", response_class=HTMLResponse)
async def viewer_frame() -> HTMLResponse:
    return HTMLResponse(_page(), headers={"Cache-Control": "no-cache"})
