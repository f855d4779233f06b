"""Localizing a prism of known shape from one pass through the beams, and a
polygonal hole from edge points (twin-physics section 8), on readings only.

A pass latches the module's reported position at each beam's break and make.
A prism that does not turn during the pass breaks beam j when its first vertex
reaches the line and remakes it when its last one leaves, so with c the module
position at which the part's axis is at C's origin O (as for a cylinder,
`localize.cylinder_lsq`) and n_j, p_j the calibrated line:

    n_j . c = n_j . (r_break + O - p_j) + h_j(+n, phi)     (its reach towards +n)
    n_j . c = n_j . (r_make  + O - p_j) - h_j(-n, phi)     (and towards -n)

for a pass along +y (the signs swap along -y). Six equations, three unknowns
(c and the part's angle phi in the module's frame); the widths h(+n) + h(-n)
depend on phi alone, so phi is found first on a grid (within the window the
grasp's turn allows), then all three by Gauss-Newton, with their covariance.
Hysteresis and latency push each reading along the motion as they do a
cylinder's: they cancel against the sniffer's pass in the same direction, and
do not change a width.
"""

from __future__ import annotations

import numpy as np

from .executor import Executor
from .fits import latency_shift, pass_reading_var
from .localize import BeamCalibration
from .polygon import edge_normals, edge_offsets, rotate

GRID_STEP_RAD = np.radians(0.25)
GN_STEPS = 5
STARTS = 3  # Gauss-Newton starts: the grid's lowest local minima
#: a second branch within this much chi-square of the best makes the angle ambiguous
AMBIGUOUS_CHI2 = 16.0


def _reach(v: np.ndarray, n: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The part's reach towards n (B, ..., 3, 2) at angle phi (B, ...), and its
    derivative in phi: (B, ..., 3) each."""
    w = rotate(v, phi)[..., None, :, :]  # (B, ..., 1, V, 2)
    proj = w[..., 0] * n[..., None, 0] + w[..., 1] * n[..., None, 1]  # (B, ..., 3, V)
    i = np.argmax(proj, axis=-1)[..., None]
    wi = np.take_along_axis(w[..., 0], i, axis=-1)[..., 0], np.take_along_axis(w[..., 1], i, axis=-1)[..., 0]
    reach = np.take_along_axis(proj, i, axis=-1)[..., 0]
    d_reach = -wi[1] * n[..., 0] + wi[0] * n[..., 1]  # n . (J w): J the quarter turn
    return reach, d_reach


def _equations(r_latch, cal: BeamCalibration, direction: float):
    """Per reading (B, 3, 2): its normal n (B, 3, 2), the known side b = n . (r + O - p)
    and which support it touches (+1: towards +n, -1: towards -n), for a pass along
    +y (direction 1) or -y."""
    ang = cal.angle
    n = np.stack([-np.sin(ang), np.cos(ang)], axis=-1)  # (B, 3, 2); n . y > 0
    o = cal.crossing[:, None, None, :]
    b = np.sum(n[:, :, None] * (r_latch + o - cal.point[:, :, None]), axis=-1)  # (B, 3, 2)
    # along +y the axis comes from the -n side: the break touches the +n reach, the make the -n one
    toward = np.array([1.0, -1.0]) * direction
    return n, b, toward


def _model(v, n, b, toward, phi):
    """The readings' equations n . c = b + toward * reach(toward n) at phi (B, ...):
    the right-hand side (B, ..., 3, 2) and its derivative in phi."""
    extra = phi.ndim - 1
    dirs = (n[:, :, None, :] * toward[:, None]).reshape(n.shape[:1] + (1,) * extra + (6, 2))
    reach, d_reach = _reach(v, dirs, phi)
    shape = reach.shape[:-1] + (3, 2)
    bb = b.reshape(b.shape[:1] + (1,) * extra + (3, 2))
    return bb + toward * reach.reshape(shape), toward * d_reach.reshape(shape)


def prism_lsq(r_latch: np.ndarray, cal: BeamCalibration, vertices: np.ndarray, sigma_mm: np.ndarray,
              phi0: np.ndarray, window_rad: float, direction: float = 1.0, prior_sd: float | None = None) -> dict:
    """A prism of section `vertices` (V, 2) from one pass's readings r_latch (B, 3, 2, 2)
    (reported xy at break and make of M, N, P). sigma_mm (3,): each reading's noise
    along its beam's normal. phi0 (B,): the angle the controller expects (the
    theta axis's reading), searched within +- window_rad; `prior_sd` (rad): the
    controller also knows phi0 to this (a turn it commanded from a measured angle),
    a term of the fit, which then tells apart the mirror solutions a part square to
    a beam has (the width is the same turned either way). Returns x, y (the module
    position at which the part's axis is at C), phi (rad, the module's frame), cov
    (B, 2, 2) of x, y, phi_sd, cov3 (B, 3, 3) and residual_rms (mm, over the six)."""
    bsz = r_latch.shape[0]
    n, b, toward = _equations(r_latch, cal, direction)
    w = 1.0 / np.maximum(np.asarray(sigma_mm, dtype=float), 1e-9) ** 2  # (3,)
    wk = np.repeat(w, 2)  # (6,)
    n6 = np.repeat(n, 2, axis=1)  # (B, 6, 2): the two readings of a beam share its normal
    ntn_inv = np.linalg.inv(np.einsum("bji,bjk,j->bik", n6, n6, wk))

    def solve_c(rhs):  # rhs (B, ..., 6): weighted least-squares c for each phi
        return np.einsum("bik,bjk,b...j,j->b...i", ntn_inv, n6, rhs, wk)

    # phi on a grid: for each candidate, c by least squares, and the residual
    step = min(GRID_STEP_RAD, window_rad / 8)  # a narrow window (a known angle): a finer grid
    grid = np.arange(-window_rad, window_rad + 1e-12 * step, step)
    phis = phi0[:, None] + grid[None]  # (B, G)
    rhs, _ = _model(vertices, n, b, toward, phis)
    rhs = rhs.reshape(bsz, len(grid), 6)
    c = solve_c(rhs)
    res = np.einsum("bji,bgi->bgj", n6, c) - rhs
    w_prior = 0.0 if prior_sd is None else 1.0 / prior_sd**2
    cost = np.sum(res**2 * wk, axis=-1) + w_prior * grid[None] ** 2
    # the grid's lowest local minima (a width can match at more than one angle), each searched
    # again on a grid ten times finer (the reach has kinks where its vertex changes), then
    # Gauss-Newton from each, all three unknowns, and the best fit wins
    padded = np.pad(cost, ((0, 0), (1, 1)), constant_values=np.inf)
    local = (cost <= padded[:, :-2]) & (cost <= padded[:, 2:])
    order = np.argsort(np.where(local, cost, np.inf), axis=1)[:, :STARTS]  # (B, S)
    starts = order.shape[1]
    rows = np.arange(bsz)[:, None]
    fine = np.linspace(-step, step, 21)
    phis = (phis[rows, order][..., None] + fine).reshape(bsz, -1)  # (B, S * F)
    rhs, _ = _model(vertices, n, b, toward, phis)
    rhs = rhs.reshape(bsz, phis.shape[1], 6)
    c = solve_c(rhs)
    cost = np.sum((np.einsum("bji,bgi->bgj", n6, c) - rhs) ** 2 * wk, axis=-1) + w_prior * (phis - phi0[:, None]) ** 2
    cost = cost.reshape(bsz, starts, -1)
    pick = np.argmin(cost, axis=2)  # (B, S)
    flat = np.arange(starts)[None] * len(fine) + pick
    phi, c = phis[rows, flat], c[rows, flat]  # (B, S), (B, S, 2)
    for _ in range(GN_STEPS):
        rhs, d_rhs = _model(vertices, n, b, toward, phi)
        rhs, d_rhs = rhs.reshape(bsz, starts, 6), d_rhs.reshape(bsz, starts, 6)
        res = np.einsum("bji,bsi->bsj", n6, c) - rhs
        jac = np.concatenate([np.broadcast_to(n6[:, None], res.shape + (2,)), -d_rhs[..., None]], axis=-1)
        jtj = np.einsum("bsji,bsjk,j->bsik", jac, jac, wk)
        jtj[..., 2, 2] += w_prior
        grad = np.einsum("bsji,bsj,j->bsi", jac, res, wk)
        grad[..., 2] += w_prior * (phi - phi0[:, None])
        step = np.linalg.solve(jtj, grad[..., None])[..., 0]
        c, phi = c - step[..., :2], phi - step[..., 2]
    rhs, _ = _model(vertices, n, b, toward, phi)
    res = np.einsum("bji,bsi->bsj", n6, c) - rhs.reshape(bsz, starts, 6)
    chi2 = np.sum(res**2 * wk, axis=-1) + w_prior * (phi - phi0[:, None]) ** 2  # (B, S)
    best = np.argmin(chi2, axis=1)
    phi_s, chi2_best = phi, chi2[np.arange(bsz), best]
    phi, c = phi[np.arange(bsz), best], c[np.arange(bsz), best]
    rhs, d_rhs = _model(vertices, n, b, toward, phi)
    rhs, d_rhs = rhs.reshape(bsz, 6), d_rhs.reshape(bsz, 6)
    res = np.einsum("bji,bi->bj", n6, c) - rhs
    jac = np.concatenate([n6, -d_rhs[..., None]], axis=-1)
    info = np.einsum("bji,bjk,j->bik", jac, jac, wk)
    info[:, 2, 2] += w_prior
    cov3 = np.linalg.inv(info)
    phi_sd = np.sqrt(cov3[:, 2, 2])
    # another branch that fits about as well (a keyed shape near some angles): the local
    # covariance does not describe that, so the fit says so
    other = np.abs(phi_s - phi[:, None]) > 6.0 * phi_sd[:, None]  # beyond this one's basin
    rival = np.min(np.where(other, chi2, np.inf), axis=1)
    return {"x": c[:, 0], "y": c[:, 1], "phi": phi, "cov": cov3[:, :2, :2], "phi_sd": phi_sd,
            "cov3": cov3, "residual_rms": np.sqrt(np.mean(res**2, axis=1)), "chi2": chi2_best,
            "ambiguous": rival - chi2_best < AMBIGUOUS_CHI2}


def polygon_hole_lsq(points: np.ndarray, edge: np.ndarray, vertices: np.ndarray, centre0: np.ndarray,
                     sigma_mm: float) -> dict:
    """A polygonal hole of known shape (`vertices`, (V, 2), the level set the sniffer
    flips on) from edge points (B, P, 2) in the sniffer's reported frame, each on
    its edge `edge` (P,). Unknowns: the centre, the angle and a common offset of
    every edge (the clearance, the hysteresis and the spot, unknown to the
    controller): n_e(phi) . (p - c) = d_e + delta. Gauss-Newton from centre0
    (B, 2) at angle 0. Returns centre, phi, delta, cov3 of (centre, phi),
    residual_rms."""
    n0, d0 = edge_normals(vertices)[edge], edge_offsets(vertices)[edge]  # (P, 2), (P,)
    bsz = points.shape[0]
    x = np.concatenate([centre0, np.zeros((bsz, 2))], axis=1)  # cx, cy, phi, delta
    for _ in range(GN_STEPS + 1):
        ne = rotate(n0, x[:, 2])  # (B, P, 2)
        dp = points - x[:, None, :2]
        res = np.sum(ne * dp, axis=-1) - d0 - x[:, 3, None]
        dn = np.stack([-ne[..., 1], ne[..., 0]], axis=-1)
        jac = np.concatenate([-ne, np.sum(dn * dp, axis=-1)[..., None], -np.ones(res.shape + (1,))], axis=-1)
        # (a trial that stood still, refused, has all its points at one place: kept solvable, flagged by
        # its caller's `ok`)
        jtj = np.einsum("bpi,bpk->bik", jac, jac) + 1e-12 * np.eye(4)
        x = x - np.linalg.solve(jtj, np.einsum("bpi,bp->bi", jac, res)[..., None])[..., 0]
    cov = np.linalg.inv(jtj) * sigma_mm**2
    return {"centre": x[:, :2], "phi": x[:, 2], "delta": x[:, 3], "cov": cov[:, :2, :2], "cov3": cov[:, :3, :3],
            "phi_sd": np.sqrt(cov[:, 2, 2]), "residual_rms": np.sqrt(np.mean(res**2, axis=1))}


def prism_estimate(ex: Executor, lat, cal: BeamCalibration, vp: float, direction: float,
                   prior: tuple[np.ndarray, float] | None) -> dict:
    """A held prism's pose from one pass's readings; `prior` (phi0 (B,), sd): an angle
    the controller expects to that, else it searches the grasp's whole turn about
    the theta axis's reading."""
    sc = ex.sc
    sigma = np.sqrt(pass_reading_var(ex, vp))  # one reading along its beam's normal
    r = lat.r_latch.copy()
    r[..., 1] -= direction * latency_shift(ex, vp)
    if prior is None:
        phi0, window, sd = ex.st.theta[:, 0], np.radians(sc.peg.grasp_rotation_deg + 2.0), None
    else:
        phi0, sd = prior
        window = 6.0 * sd
    return prism_lsq(r, cal, ex.model.peg_poly_mm, sigma, phi0, window, direction, prior_sd=sd)
