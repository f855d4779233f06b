"""The 3D view: an adapter from the cell's event stream to viser handles
(`live.CellView`), and its parts: the static scene, the estimates drawn on it,
the panel, the sniffer's trail and the timeline of module motions, and the
door every connection passes (`door`: Host and Origin). Only `live`, `door`,
`scene`, `gui` and `trail` import viser; `timeline` is pure, so a playback's
state can use it without a viewer."""

from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:  # `from server.view import CellView` without importing viser eagerly
    if name == "CellView":
        from .live import CellView

        return CellView
    raise AttributeError(name)
