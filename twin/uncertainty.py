"""What each estimate's own fits say of its error (beyond the paper's strategy,
whose fits give a covariance): the covariance of an estimate against the cell's
truth, and the figures a report shows beside the estimate (sigma per axis, the
1-sigma ellipse). Nothing here reads the truth.

An estimate's `cov` is what the strategy plans with: relative to C's origin and in
its module's corrected coordinates, where the calibration's own error is common to
every localization and cancels in the target. Against the truth (what a report
compares it with) that common error counts: C's origin as the calibration put it
(`BeamCalibration.crossing_cov`), and for the sniffer what its tooth correction
leaves at C.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def world_cov(estimates: dict, what: str, est: dict) -> np.ndarray | None:
    """(B, 2, 2) mm^2: the covariance of estimate `what` ("sniffer", "peg", "hole",
    "insertion") against the truth, or None where its fit gives none."""
    cov = est.get("cov")
    if cov is None:
        return None
    cal = estimates.get("calibration")
    common = 0.0 if cal is None or cal.crossing_cov is None else cal.crossing_cov
    if what == "sniffer":
        return cov + common + (est["tooth"].var() if "tooth" in est else 0.0)
    if what == "peg":
        return cov + common
    return cov


def sigma_report(cov: np.ndarray | None) -> dict[str, Any]:
    """A report's uncertainty of one estimate from its covariance (2, 2) mm^2: sigma
    per axis and radial (sqrt of the trace), and the 1-sigma ellipse (semi-axes, and
    the major axis's angle from x). Empty where there is no covariance."""
    if cov is None:
        return {}
    c = np.asarray(cov, dtype=float).reshape(2, 2) * 1e6  # um^2
    vals, vecs = np.linalg.eigh(0.5 * (c + c.T))
    vals = np.maximum(vals, 0.0)
    angle = float(np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1])))
    angle = 0.0 if vals[1] - vals[0] <= 1e-9 * max(vals[1], 1e-300) else (angle + 90.0) % 180.0 - 90.0  # a circle: 0
    return {"sigma_um": {"x": round(float(np.sqrt(max(c[0, 0], 0.0))), 4),
                         "y": round(float(np.sqrt(max(c[1, 1], 0.0))), 4),
                         "radial": round(float(np.sqrt(max(np.trace(c), 0.0))), 4)},
            "ellipse_um": {"major": round(float(np.sqrt(vals[1])), 4), "minor": round(float(np.sqrt(vals[0])), 4),
                           "angle_deg": round(angle, 3)}}
