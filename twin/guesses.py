"""The controller's rough initial guesses (twin-physics section 1, "initial
guesses"): of each hole and of the bin's pick point, given in the cross-beam
frame C, the cell's only reference.

A guess is what an operator tells the controller before anything is measured:
"rough" is the true position plus an error uniform +-`guess_error_mm` per
axis; "nominal" is the drawing's position (no knowledge of the displacement).
Either is an offset from C's origin along the work surface's axes, so a module
can use it only once it knows where C is in its own reported coordinates (the
sniffer by its tip pass, the gripper by its calibration-pin crossings or a peg
pass). The strategy reads these guesses; it never reads a true position.
"""

from __future__ import annotations

import numpy as np

from .localize import line_crossing
from .model import CellModel
from .truth import CellTruth


def true_crossing(truth: CellTruth) -> np.ndarray:
    """Where beams N and P truly cross on the work surface, (B, 2) mm."""
    return line_crossing(truth.beam_angle, truth.beam_point)


def draw_guesses(model: CellModel, truth: CellTruth, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(hole guesses (B, H, 2), pick-point guess (B, 2)), each relative to C's origin, mm."""
    sc = model.scenario
    b = truth.batch
    c_true = true_crossing(truth)
    fx, bn = sc.fixture, sc.bin
    err_h = rng.uniform(-1, 1, (b, model.n_holes, 2)) * fx.guess_error_mm
    err_p = rng.uniform(-1, 1, (b, 2)) * bn.guess_error_mm
    if fx.guess == "rough":
        holes = truth.holes + err_h - c_true[:, None]
    else:
        holes = np.broadcast_to(model.holes_nom_mm - model.crossing_nom_mm, (b, model.n_holes, 2)).copy()
    if bn.guess == "rough":
        pick = truth.bin_pick + err_p - c_true
    else:
        pick = np.broadcast_to(model.bin_pick_nom_mm - model.crossing_nom_mm, (b, 2)).copy()
    return holes, pick
