"""A recording as a viser scene recording, playable offline.

The playback view (`server.playback_view.PlaybackScene`: a CellView of its own,
on a throw-away viser server) is stepped through the recording at `fps` frames
per simulated second, under viser's scene serializer
(`ViserServer.get_scene_serializer()`, viser >= 1.0): geometry once, then the
frames' pose, colour and visibility updates with a sleep between them.

    html   a self-contained page (viser's client and the scene in one file: open it, no server)
    viser  viser's .viser file (serve it beside viser's client build, `?playbackPath=...`)
"""

from __future__ import annotations

import math
from typing import Any

from server.sessions.format import Recording
from server.sessions.playback_view import PlaybackScene
from server.sessions.playstate import Timeline

MAX_FRAMES = 20_000


def to_viser(rec: Recording, fps: float = 10.0, html: bool = True, speed: float = 1.0) -> tuple[bytes, dict[str, Any]]:
    """(file bytes, info); `speed` > 1 plays the recording faster than it ran."""
    tl = Timeline(rec)
    n = min(MAX_FRAMES, max(1, math.ceil(tl.duration_s * fps)))
    dt = tl.duration_s / n if tl.duration_s > 0 else 0.0
    scene = PlaybackScene(tl, "127.0.0.1", 0, speed=speed)
    try:
        scene.rebuild()
        scene.show(0.0, jump=True)
        serializer = scene.view.server.get_scene_serializer()
        for k in range(1, n + 1):
            serializer.insert_sleep(dt / speed)
            scene.show(min(tl.duration_s, k * dt), jump=True)  # end states: no wall-clock beam hold offline
        data = serializer.as_html().encode("utf-8") if html else serializer.serialize()
    finally:
        scene.close()
    return data, {"frames": n + 1, "duration_s": round(tl.duration_s / speed, 3)}
