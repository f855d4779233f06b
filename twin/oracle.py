"""The oracle: what each estimate should have been, from the hidden truth.
Only reports call this; the strategy never does."""

from __future__ import annotations

import numpy as np

from .localize import BeamCalibration
from .truth import CellTruth, beam_normals, reported_for_true, true_xy


def c_origin_world(truth: CellTruth, cal: BeamCalibration, cal_module: int, cal_offset: np.ndarray) -> np.ndarray:
    """Where the calibration put C's origin, in true work-surface coordinates (B, 2).
    The calibration tool's unknown offset shifts every fitted line alike, so C's
    origin is defined by the calibration, not by the beams' true crossing."""
    return true_xy(truth, cal_module, cal.reported(cal.crossing)) + cal_offset


def at_c(truth: CellTruth, module: int, c_world: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The true value of a localization: the reported position of `module` at
    which its tool (offset from its axis) is truly at C's origin."""
    return reported_for_true(truth, module, c_world, offset)


def hole_at(truth: CellTruth, module: int, hole: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The reported position of `module` at which its tool is over hole `hole` (B,)."""
    rows = np.arange(truth.batch)
    return reported_for_true(truth, module, truth.holes[rows, hole], offset)


def calibration_errors(truth: CellTruth, cal: BeamCalibration, cal_module: int,
                       cal_offset: np.ndarray) -> dict[str, np.ndarray]:
    """Fitted beam lines against the true install: angle error (rad) in the
    platen's frame (fitted angle + platen rotation - true angle) and the
    fitted line's distance from the true line at the fitted point (mm)."""
    ang_err = cal.angle + truth.phi[:, None] - truth.beam_angle
    p = true_xy(truth, cal_module, cal.reported(cal.point)) + cal_offset[:, None]
    n = beam_normals(truth)
    off_err = np.sum(n * (p - truth.beam_point), axis=-1)
    return {"angle_rad": ang_err, "offset_mm": off_err}

