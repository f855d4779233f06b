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
from .state import HELD_PEG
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
    return {"inserted": holding & (e <= m.insert_margin_mm), "radial_error": e, "miss": miss, "holding": holding}
