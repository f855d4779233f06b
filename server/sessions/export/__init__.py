"""Exports of a recording: `export(rec, fmt)` -> (bytes, info) for the API and the CLI."""

from __future__ import annotations

from typing import Any

from server.sessions.format import Recording

#: format -> (media type, file extension)
FORMATS = {"mcap": ("application/octet-stream", ".mcap"), "html": ("text/html; charset=utf-8", ".html"),
           "viser": ("application/octet-stream", ".viser")}


def export(rec: Recording, fmt: str, fps: float | None = None) -> tuple[bytes, dict[str, Any]]:
    if fmt == "mcap":
        from server.sessions.export.mcap import to_mcap

        return to_mcap(rec, fps or 20.0)
    if fmt in ("html", "viser"):
        from server.sessions.export.viser import to_viser

        return to_viser(rec, fps or 10.0, html=fmt == "html")
    raise ValueError(f"unknown export format {fmt!r}; valid: {', '.join(FORMATS)}")
