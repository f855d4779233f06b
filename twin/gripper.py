"""The three-finger gripper's physics (twin-physics sections 1 and 2): what
its fingers truly catch when they close, and where the part then sits.

The controller commands the fingers; what they hold is the world's business.
A peg is captured when its axis lies within `bin.capture_radius_mm` of the
gripper's axis as the fingers close, and is then centred to within
`peg.grasp_offset_mm`; farther off, the fingers close on nothing while the
controller believes it holds a peg (`state.gripped`), until a pass through the
beams shows otherwise. Everything here may read the hidden truth.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .events import Grasp
from .model import GRIPPER
from .state import HELD_NAMES, HELD_NONE, HELD_PEG, HELD_PIN, part_angle

if TYPE_CHECKING:  # the executor imports nothing from here
    from .executor import Executor


def _centred(ex: Executor) -> np.ndarray:
    """A three-finger grasp centres the part to within grasp_offset_mm (uniform in a disc), (B, 2)."""
    b = ex.st.batch
    r = ex.sc.peg.grasp_offset_mm * np.sqrt(ex.rng.uniform(0, 1, b))
    a = ex.rng.uniform(0, 2 * np.pi, b)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def _turned(ex: Executor) -> np.ndarray:
    """A prism's turn in the fingers, uniform +- peg.grasp_rotation_deg, (B,) rad; a
    cylinder's turn changes nothing and is not drawn."""
    if not ex.model.polygon:
        return np.zeros(ex.st.batch)
    return ex.rng.uniform(-1, 1, ex.st.batch) * np.radians(ex.sc.peg.grasp_rotation_deg)


def take_pin(ex: Executor) -> None:
    """Close on the calibration pin (it sits in a fixed holder: always captured)."""
    st = ex.st
    live = ex.moving(GRIPPER)
    st.held[live] = HELD_PIN
    st.gripped[live] = HELD_PIN
    st.grasp = np.where(live[:, None], _centred(ex), st.grasp)
    st.grasp_rot = np.where(live, 0.0, st.grasp_rot)  # the round pin's turn is of no account
    emit_grasp(ex)


def close_on_peg(ex: Executor) -> np.ndarray:
    """Close the fingers at the pick point, the gripper down in the tray. Returns
    (B,) bool: a peg was captured (the truth; the controller assumes so)."""
    st, tr = ex.st, ex.truth
    axis = st.p_true[:, GRIPPER] + st.eps[:, GRIPPER]
    caught = ex.moving(GRIPPER) & (np.linalg.norm(axis - tr.bin_pick, axis=-1) <= ex.sc.bin.capture_radius_mm)
    caught &= st.pegs_left > 0
    st.held = np.where(caught, HELD_PEG, st.held)
    st.grasp = np.where(caught[:, None], _centred(ex), st.grasp)
    st.grasp_rot = np.where(caught, _turned(ex), st.grasp_rot)
    st.pegs_left = st.pegs_left - caught
    st.gripped = np.where(ex.moving(GRIPPER), HELD_PEG, st.gripped)
    # for reports: the controller learns it only from a pass
    st.hidden["caught"] = np.where(ex.moving(GRIPPER), caught, st.hidden.get("caught", caught))
    st.hidden["missed_picks"] = st.hidden.get("missed_picks", 0) + (ex.moving(GRIPPER) & ~caught)
    emit_grasp(ex)
    return caught


def open_fingers(ex: Executor, into_bin: bool) -> None:
    """Open the fingers: the part is released (into the bin: a peg goes back in)."""
    st = ex.st
    live = ex.moving(GRIPPER)
    if into_bin:
        st.pegs_left = st.pegs_left + (live & (st.held == HELD_PEG))
    st.held = np.where(live, HELD_NONE, st.held)
    st.gripped = np.where(live, HELD_NONE, st.gripped)
    emit_grasp(ex)


def release_where(ex: Executor, mask: np.ndarray) -> None:
    """Open the fingers in the trials of `mask` only (a peg left in its hole)."""
    st = ex.st
    st.held = np.where(mask, HELD_NONE, st.held)
    st.gripped = np.where(mask, HELD_NONE, st.gripped)
    emit_grasp(ex)


def emit_grasp(ex: Executor) -> None:
    """Say on the stream what the fingers now hold (a batch of one only), at the gripper's time."""
    if ex.sink is None:
        return
    st = ex.st
    part = round(float(np.degrees(part_angle(ex.truth, st)[0])), 6) if ex.model.polygon else None
    ex.emit(Grasp(float(st.clock[0, GRIPPER]), HELD_NAMES[int(st.held[0])], HELD_NAMES[int(st.gripped[0])],
                  [round(float(v), 9) for v in st.grasp[0]], int(st.pegs_left[0]), part))


def note_calibration_tool(ex: Executor, module: int) -> None:
    """Keep, for reports only (the oracle), whose true offset the calibration's lines
    carry: the pin's grasp, or the sniffer tip's offset."""
    st = ex.st
    st.hidden["calibration"] = (module, st.grasp.copy() if module == GRIPPER else ex.truth.sniffer_offset)
