"""Least-squares fits of the beyond-the-paper strategy, with their covariance
(twin-physics section 7), on latched readings only (no truth here):

- the beam lines and the calibrating module's tooth error, jointly, from
  perpendicular crossings at sub-pitch offsets;
- a second module's offset from the cross-beam frame and its tooth error, from
  its own crossings of the calibrated lines;
- a circle through N >= 6 hole-edge points.

Every fit weighs each reading by the sensor's stated noise (datasheet values,
the scenario's), so its covariance is a prediction the campaign can check.
Positions mm, angles rad; B trials first.
"""

from __future__ import annotations

from dataclasses import replace
from statistics import NormalDist

import numpy as np

from .localize import BeamCalibration, N, P, fit_line
from .tooth import Tooth, basis

RIDGE = 1e-12  # relative: keeps a normal matrix invertible where a trial has no reading of a term


def _solve(a: np.ndarray, w: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares step: a (B, K, U), weights w (B, K), residuals f (B, K).
    Returns (the step that zeroes f to first order (B, U), inverse normal matrix (B, U, U))."""
    ata = np.einsum("bku,bk,bkv->buv", a, w, a)
    scale = np.max(np.abs(np.diagonal(ata, axis1=1, axis2=2)), axis=1)
    ata = ata + (RIDGE * scale + 1e-300)[:, None, None] * np.eye(a.shape[-1])
    inv = np.linalg.inv(ata)
    return -np.einsum("buv,bkv,bk,bk->bu", inv, a, w, f), inv


def _switch_terms(r_b: np.ndarray, r_m: np.ndarray, sgn: np.ndarray | None, pitch: float):
    """Per switch (2K of them): reported xy (B, 2K, 2), tooth basis (B, 2K, 2, 4), the
    columns of the effective radius and of the direction bias (B, 2K) each, and
    whether the bias is an unknown (crossings both ways).

    A crossing along +-n (sgn) breaks with the axis at -sgn R from the line and
    makes at +sgn R (R: the tool's radius and the switching level); hysteresis and
    latency move both readings along the motion by beta: n . q - d = kappa sgn R +
    sgn beta, kappa = -1 at the break, +1 at the make. Every switch is one equation,
    so the tooth error at each reading counts, not only at their midpoint (the two
    readings of a 4 mm pin are about 2.5 pitches apart: their midpoint hides it)."""
    k = r_b.shape[1]
    s = np.ones(k) if sgn is None else np.asarray(sgn, dtype=float)
    r = np.concatenate([r_b, r_m], axis=1)
    kappa = np.concatenate([-np.ones(k), np.ones(k)])
    ss = np.concatenate([s, s])
    b = r.shape[0]
    col_r = np.broadcast_to(kappa * ss, (b, 2 * k))
    col_beta = np.broadcast_to(ss, (b, 2 * k))
    return r, basis(r, pitch), col_r, col_beta, not np.all(s == s[0])


def lines_and_tooth(r_b: np.ndarray, r_m: np.ndarray, beam: np.ndarray, valid: np.ndarray, sigma: float,
                    pitch: float, module: int, span_mm=(0.0, 0.0, 0.0),
                    sgn: np.ndarray | None = None) -> tuple[BeamCalibration, Tooth, dict]:
    """The three beam lines and the calibrating module's tooth error from K
    perpendicular crossings: r_b, r_m (B, K, 2) the reported xy latched at break
    and make, beam (K,) which beam each crosses, valid (B, K), sigma each switch's
    noise along the normal (mm), sgn (K,) each crossing's direction along the
    normal. Unknowns: theta (3), d (3), the tooth (4), R, and beta when the
    crossings go both ways; Gauss-Newton from the per-beam total-least-squares fits
    of the midpoints. Returns the calibration (lines in corrected coordinates), the
    tooth, and {"chi2", "dof", "radius", "bias"}."""
    b, k = r_b.shape[:2]
    r, phi, col_r, col_beta, two_way = _switch_terms(r_b, r_m, sgn, pitch)
    beam2 = np.concatenate([beam, beam])
    w = np.where(np.concatenate([valid, valid], axis=1), 1.0 / max(sigma, 1e-6) ** 2, 0.0)
    mid = 0.5 * (r_b + r_m)
    theta = np.zeros((b, 3))
    d = np.zeros((b, 3))
    for j in range(3):
        theta[:, j], c0, _ = fit_line(mid[:, beam == j])
        d[:, j] = -np.sin(theta[:, j]) * c0[:, 0] + np.cos(theta[:, j]) * c0[:, 1]
    half = np.abs(np.sum((r_m - r_b) * np.stack([-np.sin(theta[:, beam]), np.cos(theta[:, beam])], -1), -1))
    x = np.concatenate([theta, d, np.zeros((b, 4)), 0.5 * half.mean(axis=1)[:, None], np.zeros((b, 1))], axis=1)
    onehot = (beam2[:, None] == np.arange(3)[None]).astype(float)  # (2K, 3)

    def residual(x):
        th = x[:, :3][:, beam2]
        n = np.stack([-np.sin(th), np.cos(th)], axis=-1)
        q = r + np.einsum("bkij,bj->bki", phi, x[:, 6:10])
        f = np.sum(n * q, axis=-1) - x[:, 3:6][:, beam2] - col_r * x[:, 10:11] - col_beta * x[:, 11:12]
        return f, n, th, q

    used = slice(0, 12 if two_way else 11)
    for _ in range(3):
        f, n, th, q = residual(x)
        t = np.stack([-np.cos(th), -np.sin(th)], axis=-1)
        a = np.concatenate([np.sum(t * q, axis=-1)[..., None] * onehot[None], -np.broadcast_to(onehot, (b, 2 * k, 3)),
                            np.einsum("bki,bkij->bkj", n, phi), -col_r[..., None], -col_beta[..., None]], axis=-1)
        step, inv = _solve(a[..., used], w, f)
        x[:, used] += step
    f, n, th, q = residual(x)
    theta, d = x[:, :3], x[:, 3:6]
    rms = np.stack([np.sqrt(np.sum(w[:, beam2 == j] * f[:, beam2 == j] ** 2, axis=1)
                            / np.maximum(np.sum(w[:, beam2 == j], axis=1), 1e-300)) * max(sigma, 1e-6)
                    for j in range(3)], axis=-1)
    # a point on each line: the crossings' midpoints' centroid, projected onto it
    qm = 0.5 * (q[:, :k] + q[:, k:])
    point = np.zeros((b, 3, 2))
    for j in range(3):
        nj = np.stack([-np.sin(theta[:, j]), np.cos(theta[:, j])], axis=-1)
        cj = qm[:, beam == j].mean(axis=1)
        point[:, j] = cj - (np.sum(nj * cj, axis=-1) - d[:, j])[:, None] * nj
    cal = BeamCalibration(theta.copy(), point, rms, module=module, span_mm=span_mm)
    at = [N, P, 3 + N, 3 + P, 6, 7, 8, 9]
    with np.errstate(invalid="ignore", divide="ignore"):  # (a trial that did not move has no lines)
        cal = replace(cal, crossing_cov=crossing_cov(theta, inv[:, at][:, :, at], cal.crossing, pitch),
                      line_cov=np.stack([inv[:, [j, 3 + j]][:, :, [j, 3 + j]] for j in range(3)], axis=1))
    dof = (w > 0).sum(axis=1) - (used.stop or 0)
    return cal, Tooth(x[:, 6:10].copy(), inv[:, 6:10, 6:10], pitch), {
        "chi2": np.sum(w * f**2, axis=1), "dof": dof, "radius": x[:, 10], "bias": x[:, 11]}


def crossing_cov(theta: np.ndarray, cov: np.ndarray, p: np.ndarray, pitch: float) -> np.ndarray:
    """(B, 2, 2) covariance of C's origin in the calibrating module's reported
    coordinates, r = p - tau(r), p (B, 2) where lines N and P (n_j . p = d_j, n_j =
    (-sin theta_j, cos theta_j)) cross, from the covariance (B, 8, 8) of (theta_N,
    theta_P, d_N, d_P, the tooth's 4 coefficients): dp = A^-1 (dd_j - (dn_j/dtheta_j
    . p) dtheta_j), d tau = basis(r) d coef."""
    th = theta[:, [N, P]]
    a = np.stack([-np.sin(th), np.cos(th)], axis=-1)  # rows n_N, n_P
    dn = np.stack([-np.cos(th), -np.sin(th)], axis=-1)
    det = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]  # 0 only in a trial that did not calibrate
    det = np.where(np.abs(det) > 1e-12, det, np.inf)
    adj = np.stack([np.stack([a[:, 1, 1], -a[:, 0, 1]], -1), np.stack([-a[:, 1, 0], a[:, 0, 0]], -1)], 1)
    ainv = adj / det[:, None, None]
    g = np.zeros(p.shape[:1] + (2, 4))
    g[:, [0, 1], [0, 1]] = -np.sum(dn * p[:, None], axis=-1)
    g[:, [0, 1], [2, 3]] = 1.0
    j = np.concatenate([ainv @ g, -basis(p, pitch)], axis=-1)
    return j @ cov @ np.swapaxes(j, 1, 2)


def offset_and_tooth(r_b: np.ndarray, r_m: np.ndarray, beam: np.ndarray, valid: np.ndarray, sigma: float,
                     cal: BeamCalibration, pitch: float,
                     sgn: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, Tooth, dict]:
    """A second module (the sniffer) crosses the calibrated lines: its offset s
    (B, 2) from the calibration's corrected frame (its tool is at q + s there),
    its own tooth, its tool's effective radius and direction bias, linearly:
    n_j . (q + s) - d_j = kappa sgn R + sgn beta per switch. Returns (the module's
    corrected position at which its tool is at C's origin (B, 2), its covariance
    (B, 2, 2), the tooth, {"chi2", "dof", "radius"})."""
    b, k = r_b.shape[:2]
    r, phi, col_r, col_beta, two_way = _switch_terms(r_b, r_m, sgn, pitch)
    beam2 = np.concatenate([beam, beam])
    th = cal.angle[:, beam2]
    n = np.stack([-np.sin(th), np.cos(th)], axis=-1)  # (B, 2K, 2)
    d = np.sum(n * cal.point[:, beam2], axis=-1)
    w = np.where(np.concatenate([valid, valid], axis=1), 1.0 / max(sigma, 1e-6) ** 2, 0.0)
    cols = [n, np.einsum("bki,bkij->bkj", n, phi), -col_r[..., None]] + ([-col_beta[..., None]] if two_way else [])
    a = np.concatenate(cols, axis=-1)
    f0 = np.sum(n * r, axis=-1) - d
    x, inv = _solve(a, w, f0)
    res = f0 + np.einsum("bku,bu->bk", a, x)
    c_at = cal.crossing - x[:, :2]
    # the residual's check counts the calibrated lines' own error at each switch beside the switch's
    # noise (the fit cannot: it takes the lines as given)
    w_check = w
    if cal.line_cov is not None:
        dn = np.stack([-np.cos(th), -np.sin(th)], axis=-1)
        g = np.stack([np.sum(dn * (r + x[:, None, :2]), axis=-1), -np.ones(th.shape)], axis=-1)  # (B, 2K, 2)
        var_line = np.einsum("bki,bkij,bkj->bk", g, cal.line_cov[:, beam2], g)
        w_check = np.where(w > 0, 1.0 / (1.0 / np.where(w > 0, w, 1.0) + var_line), 0.0)
    return c_at, inv[:, :2, :2], Tooth(x[:, 2:6], inv[:, 2:6, 2:6], pitch), {
        "chi2": np.sum(w_check * res**2, axis=1), "dof": (w > 0).sum(axis=1) - a.shape[-1], "radius": x[:, 6]}


def circle(points: np.ndarray, valid: np.ndarray, sigma: float) -> dict:
    """A circle through edge points (B, N, 2) (valid (B, N)), each off the true
    edge by noise sigma (mm) along the radius: algebraic start, then three
    Gauss-Newton steps on the geometric residual. Returns centre (B, 2),
    diameter (B,), cov (B, 2, 2) of the centre, chi2 and dof."""
    w = valid.astype(float)
    nv = np.maximum(w.sum(axis=1), 1.0)
    origin = np.sum(points * w[..., None], axis=1) / nv[:, None]  # (fit about the points' centroid)
    points = points - origin[:, None]
    # algebraic (Kasa) fit: x^2 + y^2 + D x + E y + F = 0
    a = np.concatenate([points, np.ones(points.shape[:2] + (1,))], axis=-1)
    rhs = -np.sum(points**2, axis=-1)
    ata = np.einsum("bku,bk,bkv->buv", a, w, a)
    ata = ata + (RIDGE * np.max(np.abs(np.diagonal(ata, axis1=1, axis2=2)), axis=1) + 1e-300)[:, None, None] * np.eye(3)
    sol = np.linalg.solve(ata, np.einsum("bku,bk,bk->bu", a, w, rhs)[..., None])[..., 0]
    c = -0.5 * sol[:, :2]
    rad = np.sqrt(np.maximum(np.sum(c**2, axis=-1) - sol[:, 2], 0.0))
    wt = w / sigma**2
    for _ in range(3):
        dv = points - c[:, None]
        dist = np.maximum(np.linalg.norm(dv, axis=-1), 1e-12)
        f = dist - rad[:, None]
        jac = np.concatenate([-dv / dist[..., None], -np.ones(f.shape + (1,))], axis=-1)
        step, inv = _solve(jac, wt, f)
        c, rad = c + step[:, :2], rad + step[:, 2]
    f = np.linalg.norm(points - c[:, None], axis=-1) - rad[:, None]
    return {"centre": c + origin, "diameter": 2 * rad, "cov": inv[:, :2, :2], "chi2": np.sum(wt * f**2, axis=1),
            "dof": nv - 3}


def flagged(chi2: np.ndarray, dof: np.ndarray, p: float) -> np.ndarray:
    """(B,) a fit's chi-square beyond its distribution's 1 - p quantile: a false alarm
    in a fraction p of the fits when the readings have the stated noise. Two degrees
    of freedom have it closed form (-2 ln p); others by Wilson-Hilferty, within a few
    percent of the tail's probability from 3 degrees of freedom up."""
    k = np.maximum(dof, 1).astype(float)
    h = 2.0 / (9.0 * k)
    z = NormalDist().inv_cdf(1.0 - p)
    return chi2 > np.where(k == 2, -2.0 * np.log(p), k * (1.0 - h + z * np.sqrt(h)) ** 3)


def miss_probability(cov: np.ndarray, margin: float, n_angles: int = 64) -> np.ndarray:
    """P(|e| > margin) for e ~ N(0, cov), cov (B, 2, 2): in polar coordinates the
    radial integral is closed form, P(|e| <= R) = 1/(2 pi sqrt(det)) *
    int_0^2pi (1 - exp(-R^2 q / 2)) / q dtheta with q = u' cov^-1 u."""
    th = (np.arange(n_angles) + 0.5) * (2 * np.pi / n_angles)
    u = np.stack([np.cos(th), np.sin(th)], axis=-1)  # (A, 2)
    cov = cov + 1e-14 * np.eye(2)  # (a noiseless model)
    inv = np.linalg.inv(cov)
    q = np.einsum("ai,bij,aj->ba", u, inv, u)
    det = np.linalg.det(cov)
    inside = np.sum((1.0 - np.exp(-0.5 * margin**2 * q)) / q, axis=1) * (2 * np.pi / n_angles)
    return np.clip(1.0 - inside / (2 * np.pi * np.sqrt(det)), 0.0, 1.0)
