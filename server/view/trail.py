"""Tool paths as polylines that grow while a module moves.

A path is drawn in chunks: full chunks are added once and never resent; only
the live chunk (at most `CHUNK` corners plus the tool's current position) is
updated each frame, so a long spiral search costs the same per frame as a
short move. Corners come from the events (a motion's end, the spiral's
vertices), not from sampling frames, so instant mode draws the exact path.
Only the low part of a path is drawn (tool tip below `z_max_mm`: sniffing,
passes through the beams, insertion), not transport at safe height."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np
import viser

from server.view.scene import M, hidden_segment
from server.view.timeline import Track

CHUNK = 64
MAX_CHUNKS = 400


class Trail:
    def __init__(self, scene: viser.SceneApi, name: str, color, z_max_mm: float):
        self.scene, self.name, self.color, self.z_max = scene, name, color, z_max_mm
        self.frozen: deque[viser.LineSegmentsHandle] = deque()
        self.corners: list[np.ndarray] = []  # world mm (3,), the live chunk
        self.last_t = 0.0
        self.n = 0
        self.live = scene.add_line_segments(f"{name}/live", hidden_segment(), color, thickness=2.0,
                                            thickness_units="screen", visible=False)

    def _segments(self, pts: list[np.ndarray]) -> np.ndarray:
        if len(pts) < 2:
            return np.zeros((0, 2, 3))
        a = np.asarray(pts)
        seg = np.stack([a[:-1], a[1:]], axis=1)
        low = (seg[:, 0, 2] <= self.z_max) & (seg[:, 1, 2] <= self.z_max)
        moved = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=-1) > 1e-6
        return seg[low & moved] * M

    def restart(self, here: np.ndarray, t: float) -> None:
        for h in self.frozen:
            h.remove()
        self.frozen.clear()
        self.corners = [np.asarray(here, dtype=float)]
        self.last_t = t

    def advance(self, track: Track, t: float, world: Callable[[np.ndarray], np.ndarray]) -> None:
        """Add the corners passed in (last_t, t] and redraw the live chunk up to now."""
        self.last_t = min(self.last_t, t)
        for mv in track.moves:
            if mv.t1 <= self.last_t or mv.t0 > t:
                continue
            vs = mv.vertices(self.last_t, t)
            if vs:
                pts = world(np.array([p for _, p in vs]))
                for p in pts:
                    self._push(p)
        self.last_t = t
        here = world(track.at(t)[None])[0]
        seg = self._segments(self.corners + [here])
        if len(seg):
            self.live.points = seg.astype(np.float32)
            self.live.visible = True
        else:
            self.live.visible = False

    def _push(self, p: np.ndarray) -> None:
        self.corners.append(p)
        if len(self.corners) > CHUNK:
            seg = self._segments(self.corners)
            if len(seg):
                self.n += 1
                self.frozen.append(self.scene.add_line_segments(
                    f"{self.name}/c{self.n}", seg.astype(np.float32), self.color, thickness=2.0,
                    thickness_units="screen"))
                if len(self.frozen) > MAX_CHUNKS:
                    self.frozen.popleft().remove()
            self.corners = [self.corners[-1]]
