"""A held prism's section against the beams (twin-physics section 8): how far
it reaches towards each beam's line, from either side, at a height above its
tip; and, for a vertical move, the height at which that reach meets a level.

A convex prism moving without turning is, to each beam, a cylinder whose radius
depends on the side it comes from: the beam breaks when the part's first vertex
crosses the line (its support towards the line) and remakes when its last one
leaves (the support on the far side). So the beams' closed forms and Newton
steps (`twin.sensors`) take a reach per beam and side, (B, 3, 2): side 0 is the
reach towards -n (the part's axis on the +n side of the line), side 1 towards
+n. A cylinder's is its radius on both sides. Near the tip a 45 deg chamfer
moves every edge in by (chamfer - h): the mitred section's vertices move along
their miters.
"""

from __future__ import annotations

import numpy as np

from .model import CellModel
from .polygon import miters, rotate
from .state import HELD_PEG, TOOL_HELD, CellState, part_angle, tool_radius_at, tool_section
from .truth import CellTruth, beam_normals


def is_prism(model: CellModel, state: CellState, tool: int) -> np.ndarray:
    """(B,) bool: the tool is a held prismatic peg."""
    if tool != TOOL_HELD or not model.polygon:
        return np.zeros(state.batch, dtype=bool)
    return state.held == HELD_PEG


def section_terms(model: CellModel, truth: CellTruth, state: CellState) -> tuple[np.ndarray, np.ndarray]:
    """The held prism's reach towards each beam at its full section, a (B, 3, 2, V),
    and how fast each vertex's reach shrinks per mm of chamfer inset, c (B, 3, 2, V)."""
    n = beam_normals(truth)  # (B, 3, 2)
    toward = np.stack([-n, n], axis=2)  # (B, 3, 2 sides, 2)
    ang = part_angle(truth, state)
    v = rotate(model.peg_poly_mm, ang)[:, None, None]  # (B, 1, 1, V, 2)
    m = rotate(miters(model.peg_poly_mm), ang)[:, None, None]
    a = v[..., 0] * toward[..., None, 0] + v[..., 1] * toward[..., None, 1]
    c = m[..., 0] * toward[..., None, 0] + m[..., 1] * toward[..., None, 1]
    return a, c


def beam_reach(model: CellModel, truth: CellTruth, state: CellState, tool: int, h: np.ndarray) -> np.ndarray:
    """(B, 3, 2) how far a tool's section at height h (B,) above its tip reaches towards
    each beam's line from either side, mm (0 where the tool does not reach height h)."""
    rad = tool_radius_at(model, state, tool, h)
    out = np.broadcast_to(rad[:, None, None], (state.batch, 3, 2)).copy()
    prism = is_prism(model, state, tool)
    if prism.any():
        a, c = section_terms(model, truth, state)
        _, cham = tool_section(model, state, tool)
        inset = np.clip(cham - h, 0.0, None)[:, None, None, None]
        reach = np.max(a - inset * c, axis=-1)
        out = np.where(prism[:, None, None], np.where((h >= 0)[:, None, None], reach, 0.0), out)
    return out


def vertical_switch(model: CellModel, truth: CellTruth, state: CellState, g_signed: np.ndarray, cham: np.ndarray,
                    level: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A vertical move of the held prism whose axis is at signed distance g_signed (B, 3)
    from each beam's line: the height above its tip (B, 3, 2) at which its section's
    reach on that side meets each level, and whether it ever does (`switch_height`)."""
    a, c = section_terms(model, truth, state)
    side = np.where(g_signed > 0, 0, 1)[:, :, None, None]
    a = np.take_along_axis(a, side, axis=2)[:, :, 0]
    c = np.take_along_axis(c, side, axis=2)[:, :, 0]
    return switch_height(a, c, cham, level)


def switch_height(a: np.ndarray, c: np.ndarray, cham: np.ndarray, level: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a vertical move: the height above the tip (B, 3, 2) at which the section's
    reach (vertex terms a, c (B, 3, V) on the side the axis is) first meets each
    `level` (B, 3, 2), and whether the full section reaches it at all."""
    a, c = a[:, :, None], c[:, :, None]  # (B, 3, 1, V)
    lv = level[..., None]
    ch = cham[:, None, None, None]
    at_tip = a - ch * c >= lv
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.where(at_tip, 0.0, np.where((a >= lv) & (c > 0), ch - (a - lv) / c, np.inf))
    return np.min(h, axis=-1), np.max(a, axis=-1) > level
