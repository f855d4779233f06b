"""The outcome of an insertion (twin-physics section 6), from the hidden truth.

At the moment the peg reaches the hole, e is the true radial distance between
the peg's axis and the hole's axis: inserted iff e <= c/2 (+ the chamfer's
lateral push). The strategy asks; only this rule, and the sensors, look at
where things truly are.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .model import GRIPPER
from .polygon import edge_normals, edge_offsets, rotate, wrap_symmetric
from .state import HELD_PEG, part_angle
from .truth import true_xy

if TYPE_CHECKING:
    from .executor import Executor


def insertion_outcome(ex: Executor, hole: np.ndarray) -> dict[str, np.ndarray]:
    """The gripper stands over `hole` (B,) just above the plate. Returns
    `inserted` (B,) bool (a truly held peg inside the margin), `radial_error`
    (B,) mm, `miss` (B, 2) mm (peg axis minus hole axis) and `holding` (B,) bool
    (a peg was truly in the fingers)."""
    st, tr, m = ex.st, ex.truth, ex.model
    rows = np.arange(st.batch)
    peg = true_xy(tr, GRIPPER, st.r[:, GRIPPER, :2]) + st.eps[:, GRIPPER] + st.grasp
    miss = peg - tr.holes[rows, hole]
    e = np.linalg.norm(miss, axis=-1)
    holding = st.held == HELD_PEG
    if m.polygon:
        return _prism_outcome(ex, hole, miss, e, holding)
    return {"inserted": holding & (e <= m.insert_margin_mm), "radial_error": e, "miss": miss, "holding": holding}


def _prism_outcome(ex: Executor, hole, miss, e, holding) -> dict[str, np.ndarray]:
    """A prism (twin-physics section 8): inserted iff every vertex of the peg's section
    at its true pose lies inside every wall of the hole's (grown by c / 2, turned with
    its plate), each wall's margin widened by the chamfer's lateral push. Adds
    `angle_error` (B,) rad (modulo the shape's symmetry) and `overlap` (B,) mm: how far
    the worst vertex stands beyond its wall's margin (negative: the room it had)."""
    st, tr, m = ex.st, ex.truth, ex.model
    push = m.insert_margin_mm - 0.5 * m.clearance_mm  # the chamfer's lateral push, as for a cylinder
    # the peg's vertices in the hole's frame (B, V, 2)
    rel = rotate(m.peg_poly_mm, part_angle(tr, st) - tr.plate_rot) + rotate(miss[:, None, :], -tr.plate_rot)
    walls = edge_normals(m.hole_poly_mm)  # the hole's frame
    beyond = np.max(rel @ walls.T - edge_offsets(m.hole_poly_mm) - push, axis=(1, 2))
    angle = wrap_symmetric(part_angle(tr, st) - tr.plate_rot, m.peg_symmetry)
    return {"inserted": holding & (beyond <= 0), "radial_error": e, "miss": miss, "holding": holding,
            "angle_error": angle, "overlap": beyond}
