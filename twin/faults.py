"""Injected faults (beyond the paper; scenario section `faults`): the world
changing behind the controller's back. Each is physics, so it may touch the
hidden truth; the strategy only triggers it where it happens and never sees it."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .events import Fault
from .gripper import emit_grasp

if TYPE_CHECKING:
    from .executor import Executor


def knock_beam(ex: Executor) -> None:
    """Beam N knocked by `faults.beam_bump_mrad` about its true point, after it was calibrated."""
    bump = ex.sc.faults.beam_bump_mrad
    if bump and not ex.st.hidden.get("knocked", False):  # once: a recalibration measures the knocked beam
        ex.st.hidden["knocked"] = True
        ex.truth.beam_angle[:, 1] += bump * 1e-3
        ex.emit(Fault(float(ex.now()[0]), "beam N knocked", mrad=float(bump)))


def slip_peg(ex: Executor) -> None:
    """The peg slips in the fingers by `faults.peg_slip_um`, in a random direction, after its pass."""
    slip_um = ex.sc.faults.peg_slip_um
    if slip_um > 0:
        st = ex.st
        a = ex.rng.uniform(0, 2 * np.pi, st.batch)
        st.grasp = st.grasp + slip_um * 1e-3 * np.stack([np.cos(a), np.sin(a)], axis=-1)
        ex.emit(Fault(float(ex.now()[0]), "peg slipped", um=float(slip_um)))
        emit_grasp(ex)
