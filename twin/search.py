"""The spiral search for a hole (Algorithm 2, step 3), the strategy's side:
an Archimedean spiral at search speed from the assumed location until the
sniffer reads HOLE (pitch below the smallest expected hole, give up beyond a
radius). The executor's side, the motion and its sensing, is `twin.spiral`."""

from __future__ import annotations

import numpy as np

from .errors import StrategyError
from .events import mm
from .executor import Executor
from .spiral import spiral


def search_hole(ex: Executor, module: int, centre: np.ndarray, cat: str) -> np.ndarray:
    """Spiral from `centre` (B, 2) unless the spot already reads HOLE; a chord that
    grazes the edge can read HOLE and, braking, SURFACE again: then search again
    from where it stopped. Returns (B,) bool: the spot reads HOLE. A batch of one
    that finds nothing raises StrategyError."""
    sg = ex.sc.strategy
    verts = spiral_vertices(sg.spiral_pitch_mm, sg.spiral_max_radius_mm, sg.spiral_step_mm)
    found, hit = spiral(ex, module, centre, verts, cat)
    if np.any(hit & ~found):
        found, _ = spiral(ex, module, ex.st.r[:, module, :2].copy(), verts, cat, active=hit & ~found)
    if ex.st.batch == 1 and not (found | hit)[0]:
        raise StrategyError(f"spiral search found no hole within {sg.spiral_max_radius_mm} mm "
                            f"of the guess {mm(centre)}")
    return found


def spiral_vertices(pitch: float, r_max: float, step: float) -> np.ndarray:
    """Vertices (N, 2) of an Archimedean spiral r = pitch * theta / 2pi, about
    `step` apart along the curve, out to r_max."""
    # arc length from the centre ~ pitch theta^2 / 4pi (exact enough for spacing)
    s_max = np.pi * r_max**2 / pitch + r_max
    s = np.arange(0.0, s_max + step, step)
    theta = np.sqrt(4 * np.pi * s / pitch)
    r = pitch * theta / (2 * np.pi)
    keep = r <= r_max + 1e-9
    v = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)[keep]
    return v
