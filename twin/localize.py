"""The paper's localization equations, on latched readings only (no truth here).

Algorithm 1 (section 3.2): a cylinder passed through the beams along +y.
Algorithm 2 (section 3.3): a hole from the four edge points of Fig. 6.
All positions are reported module coordinates, mm; angles rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tooth import Tooth

M, N, P = 0, 1, 2


@dataclass(frozen=True)
class BeamCalibration:
    """Fitted beam lines in the calibrating module's reported frame."""

    angle: np.ndarray  # (B, 3) rad
    point: np.ndarray  # (B, 3, 2) a point on each fitted line, mm
    residual_rms: np.ndarray  # (B, 3) mm
    module: int = 0  # the module whose reported frame the lines are in (0: the gripper)
    span_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)  # spread of each beam's crossings along x
    #: the calibrating module's estimated tooth error (beyond the paper): the lines are then in its
    #: corrected coordinates (`twin.tooth`); None: in its reported coordinates
    tooth: Tooth | None = None
    #: the fit's covariance of C's origin (B, 2, 2), mm^2, where the fit gives one
    crossing_cov: np.ndarray | None = None
    #: the fit's covariance of each line's (angle, offset d in n . p = d) (B, 3, 2, 2), where it gives one
    line_cov: np.ndarray | None = None

    def reported(self, q: np.ndarray) -> np.ndarray:
        """The calibrating module's reported position for a position in the lines' frame."""
        return q if self.tooth is None else self.tooth.invert(q)

    def corrected(self, r: np.ndarray) -> np.ndarray:
        """A reported position of the calibrating module in the lines' frame."""
        return r if self.tooth is None else self.tooth.apply(r)

    @property
    def crossing(self) -> np.ndarray:
        """Where N and P cross: the origin of the cross-beam frame C, (B, 2)."""
        return line_crossing(self.angle, self.point)

    @property
    def m_offset(self) -> np.ndarray:
        """dM: beam M's y above C's origin, at C's x, (B,)."""
        c = self.crossing
        pm = self.point[:, M]
        return pm[:, 1] + np.tan(self.angle[:, M]) * (c[:, 0] - pm[:, 0]) - c[:, 1]


def line_crossing(angle: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Where lines N and P cross, (B, 2), from the beams' angles (B, 3) and a point
    on each (B, 3, 2): the fitted lines (C's origin) or the true ones alike."""
    tn, tp = np.tan(angle[:, N]), np.tan(angle[:, P])
    pn, pp = point[:, N], point[:, P]
    # pn.y + tn (x - pn.x) = pp.y + tp (x - pp.x)
    x = (pp[:, 1] - pn[:, 1] + tn * pn[:, 0] - tp * pp[:, 0]) / (tn - tp)
    return np.stack([x, pn[:, 1] + tn * (x - pn[:, 0])], axis=-1)


def fit_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Total-least-squares line through points (B, K, 2): (angle in (-pi/2, pi/2],
    centroid, rms perpendicular residual)."""
    c = points.mean(axis=1)
    d = points - c[:, None]
    sxx = np.sum(d[..., 0] ** 2, axis=1)
    syy = np.sum(d[..., 1] ** 2, axis=1)
    sxy = np.sum(d[..., 0] * d[..., 1], axis=1)
    angle = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    n = np.stack([-np.sin(angle), np.cos(angle)], axis=-1)
    res = np.sum(d * n[:, None], axis=-1)
    return angle, c, np.sqrt(np.mean(res**2, axis=1))


def cylinder_from_pass(y_latch: np.ndarray, x_pass: np.ndarray, cal: BeamCalibration) -> dict:
    """Algorithm 1 from one +y pass at reported x = x_pass (B,).

    y_latch (B, 3, 2): reported y latched at break and make of beams M, N, P.
    Returns the reported module position at which the object is at C's origin
    (`x_mm`, `y_mm`), the diameter from M, and the offset k of the object from C in x."""
    ang = cal.angle
    mid = y_latch.mean(axis=-1)  # (B, 3) midpoints: independent of the diameter
    d = np.abs(y_latch[:, M, 1] - y_latch[:, M, 0]) * np.cos(ang[:, M])  # eq. 1 with M's tilt
    tn, tp, tm = np.tan(ang[:, N]), np.tan(ang[:, P]), np.tan(ang[:, M])
    m = mid[:, N] - mid[:, P]  # travel between the diagonal midpoints
    k = m / (tn - tp)  # eq. 3 (the paper's tan(theta_n) + tan(theta_p), theta_p < 0 here)
    x_c = x_pass - k
    y_from_p = mid[:, P] - tp * k  # eq. 4
    y_from_m = mid[:, M] - cal.m_offset - tm * k  # eq. 2, corrected by M's calibrated angle
    d_diag = np.abs(y_latch[:, 1:, 1] - y_latch[:, 1:, 0]) * np.cos(ang[:, 1:])
    return {"x": x_c, "y": y_from_m, "y_from_p": y_from_p, "diameter": d, "diameter_diag": d_diag, "k": k}


def hole_from_edges(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> dict:
    """Algorithm 2 (Fig. 6): P0, P1 end a chord along x, P2, P3 the diameter
    along y through its midpoint. (B, 2) each. Returns centre and diameter."""
    h_d = np.linalg.norm(p2 - p3, axis=-1)  # eq. 5
    centre = p3 + np.stack([np.zeros_like(h_d), h_d / 2], axis=-1)  # eq. 6
    return {"centre": centre, "diameter": h_d, "chord": np.abs(p1[:, 0] - p0[:, 0])}


def cylinder_lsq(r_latch: np.ndarray, cal: BeamCalibration, sigma_mm: np.ndarray) -> dict:
    """Beyond the paper: a cylinder from all six switches of a straight pass in
    any direction, by least squares, with its uncertainty.

    r_latch (B, 3, 2, 2): reported xy latched at break and make of M, N, P. The
    midpoint of each pair is a module position at which the object's axis is on
    that beam's line, so with c the module position at which the object is at
    C's origin O, n_j . c = n_j . (m_j + O - p_j) for each calibrated line j
    (normal n_j through p_j). Three lines, two unknowns: the residual checks the
    calibration and the readings. sigma_mm (3,): each midpoint's noise along
    its beam's normal. Returns x, y, diameter (mean over the beams), cov (B, 2, 2)
    and residual_rms."""
    ang = cal.angle
    n = np.stack([-np.sin(ang), np.cos(ang)], axis=-1)  # (B, 3, 2)
    mid = r_latch.mean(axis=2)  # (B, 3, 2)
    o = cal.crossing[:, None, :]
    b = np.sum(n * (mid + o - cal.point), axis=-1)  # (B, 3)
    w = 1.0 / np.maximum(np.asarray(sigma_mm, dtype=float), 1e-9) ** 2  # (3,); a noiseless model weighs alike
    ntn = np.einsum("bji,bjk,j->bik", n, n, w)
    cov = np.linalg.inv(ntn)
    c = np.einsum("bik,bjk,bj,j->bi", cov, n, b, w)
    res = np.einsum("bji,bi->bj", n, c) - b
    d = np.abs(np.sum((r_latch[:, :, 1] - r_latch[:, :, 0]) * n, axis=-1))  # (B, 3)
    return {"x": c[:, 0], "y": c[:, 1], "diameter": d.mean(axis=1), "diameter_per_beam": d, "cov": cov,
            "residual_rms": np.sqrt(np.mean(res**2, axis=1))}
