"""The hidden ground truth of a batch of cells, and the map from a module's
reported position to where its axis truly is (twin-physics section 2):

    p_true = G((1 + s_i) r + b_i) + tooth_i(r) + eps
    G(q)   = R(phi_G) (1 + s_G) q + field(q)

The strategy never reads this module; the oracle and the sensors do.
All arrays have the batch axis first; positions are mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from numba import njit

from .model import UM, CellModel
from .sincos import BLOCK, sin_into

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class CellTruth:
    phi: np.ndarray  # (B,) platen rotation, rad
    scale: np.ndarray  # (B,) platen scale error (dimensionless)
    field_amp: np.ndarray  # (B, 2, T) mm, per axis and term
    field_k: np.ndarray  # (B, 2, T, 2) 1/mm wave vectors
    field_phase: np.ndarray  # (B, 2, T)
    b: np.ndarray  # (B, 2, 2) module start offsets [module, axis], mm
    mod_scale: np.ndarray  # (B, 2, 2) per-module scale error
    tooth_phase: np.ndarray  # (B, 2, 2)
    tooth_amp: float  # mm
    tooth_pitch: float  # mm
    sniffer_offset: np.ndarray  # (B, 2) true tip offset from its module axis, mm
    beam_angle: np.ndarray  # (B, 3) rad, true
    beam_point: np.ndarray  # (B, 3, 2) mm, a true point on each beam line
    holes: np.ndarray  # (B, H, 2) true hole centres, mm
    bin_pick: np.ndarray  # (B, 2) true pick point, mm
    plate_rot: np.ndarray | None = None  # (B,) the fixture plate's rotation about z, rad (its holes' angle)
    theta_scale: np.ndarray | None = None  # (B,) the gripper theta axis's scale error

    @property
    def batch(self) -> int:
        return self.phi.shape[0]

    @cached_property
    def plate_centre(self) -> np.ndarray:
        """(B, 2) the centre of each plate's holes, mm (the plate's box is about it);
        computed once (the interlocks ask at every move; the holes never move)."""
        h = self.holes
        total = h[:, 0]
        for i in range(1, h.shape[1]):
            total = total + h[:, i]
        return total / h.shape[1]

    @cached_property
    def _memo(self) -> dict:
        """Values derived from the truth's arrays, kept by `derived`."""
        return {}

    @cached_property
    def field_curvature(self) -> float:
        """A bound on the platen field's second derivative along any unit line,
        sum A |k|^2 over its terms, the largest in the batch, 1/mm."""
        if self.field_amp.size == 0:
            return 0.0
        return float(np.max(np.sum(np.abs(self.field_amp) * np.sum(self.field_k**2, axis=-1), axis=(1, 2))))


def derived(truth: CellTruth, key: str, compute, *sources: np.ndarray) -> np.ndarray:
    """compute(*sources), kept on the truth while the sources hold the same numbers:
    a campaign asks at every move, and a fault may change a source in place
    (`faults.knock_beam`), so each ask compares them (cheap) before reusing it.
    Callers must not write into what it returns."""
    kept = truth._memo.get(key)
    if kept is not None and all(np.array_equal(a, b) for a, b in zip(kept[0], sources, strict=True)):
        return kept[1]
    value = compute(*sources)
    truth._memo[key] = (tuple(a.copy() for a in sources), value)
    return value


def beam_normals(truth: CellTruth) -> np.ndarray:
    """(B, 3, 2) each true beam line's unit normal, (-sin, cos) of its angle."""
    return derived(truth, "beam_normals", lambda th: np.stack([-np.sin(th), np.cos(th)], axis=-1), truth.beam_angle)


def platen_linear(truth: CellTruth) -> tuple[np.ndarray, np.ndarray]:
    """((1 + s_G) cos phi_G, (1 + s_G) sin phi_G), (B,) each: the platen map's linear part."""
    def compute(phi, scale):
        g = 1.0 + scale
        return g * np.cos(phi), g * np.sin(phi)
    return derived(truth, "platen_linear", compute, truth.phi, truth.scale)


def turn_plate(holes: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Hole centres (B, H, 2) of plates turned by rot (B,) rad about their holes' centre."""
    c = holes.mean(axis=1, keepdims=True)
    d = holes - c
    cr, sr = np.cos(rot)[:, None], np.sin(rot)[:, None]
    return c + np.stack([cr * d[..., 0] - sr * d[..., 1], sr * d[..., 0] + cr * d[..., 1]], axis=-1)


def draw_plate_rotation(model: CellModel, rng: np.random.Generator, n: int) -> np.ndarray:
    """(n,) plate rotations, uniform +- the bound; none drawn (zeros) when it is 0."""
    if model.plate_rotation_rad == 0:
        return np.zeros(n)
    return rng.uniform(-1, 1, n) * model.plate_rotation_rad


def draw(model: CellModel, rng: np.random.Generator, n: int) -> CellTruth:
    """Draw n independent cells (each with its own displaced fixture and bin).
    A prismatic part's cell draws its plate's rotation and the theta axis's scale
    last, so a round part's cell draws exactly what it always did."""
    sc = model.scenario
    pl, mo, cb = sc.platen, sc.modules, sc.crossbeam
    u = rng.uniform
    T = pl.field_terms
    lam = u(pl.field_min_wavelength_mm, 3 * pl.field_min_wavelength_mm, (n, 2, T))
    ang = u(0, TWO_PI, (n, 2, T))
    k = (TWO_PI / lam)[..., None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    amp = np.full((n, 2, T), pl.field_amplitude_um * UM / np.sqrt(max(T, 1)))
    nominal_off = np.asarray(sc.sniffer.gripper_offset_mm) if model.fig3 else np.zeros(2)
    ang_err = u(-1, 1, (n, 3)) * cb.install_angle_deg * np.pi / 180
    beam_angle = model.beam_angle_nom_rad[None] + ang_err
    normal = np.stack([-np.sin(beam_angle), np.cos(beam_angle)], axis=-1)
    beam_point = model.beam_point_nom_mm[None] + normal * (u(-1, 1, (n, 3)) * cb.install_offset_mm)[..., None]
    truth = CellTruth(
        phi=u(-1, 1, n) * pl.rotation_mrad * 1e-3,
        scale=u(-1, 1, n) * pl.scale_ppm * 1e-6,
        field_amp=amp,
        field_k=k,
        field_phase=u(0, TWO_PI, (n, 2, T)),
        b=u(-1, 1, (n, 2, 2)) * mo.start_offset_mm,
        mod_scale=u(-1, 1, (n, 2, 2)) * mo.scale_ppm * 1e-6,
        tooth_phase=u(0, TWO_PI, (n, 2, 2)),
        tooth_amp=mo.tooth_amplitude_um * UM,
        tooth_pitch=mo.tooth_pitch_mm,
        sniffer_offset=nominal_off + u(-1, 1, (n, 2)) * sc.sniffer.tip_offset_mm,
        beam_angle=beam_angle,
        beam_point=beam_point,
        # the fixture is one rigid plate: every hole moves with it
        holes=model.holes_nom_mm[None] + (u(-1, 1, (n, 2)) * sc.fixture.displacement_mm)[:, None],
        bin_pick=model.bin_pick_nom_mm[None] + u(-1, 1, (n, 2)) * sc.bin.displacement_mm,
    )
    rot = draw_plate_rotation(model, rng, n)
    theta_scale = u(-1, 1, n) * mo.theta_scale_ppm * 1e-6 if model.polygon else np.zeros(n)
    holes = turn_plate(truth.holes, rot) if model.plate_rotation_rad else truth.holes
    return replace(truth, holes=holes, plate_rot=rot, theta_scale=theta_scale)


def true_xy(truth: CellTruth, module: int, r: np.ndarray) -> np.ndarray:
    """True work-surface position of module `module`'s axis when it reports r.

    r is (B, ..., 2) (extra axes between batch and xy are allowed); settled
    repeatability `eps` is not included (the caller adds it at a stop)."""
    r = np.asarray(r, dtype=float)
    if r.shape[0] != truth.batch or r.shape[-1] != 2:
        raise ValueError(f"true_xy: r is {r.shape}, wanted ({truth.batch}, ..., 2)")
    flat = np.ascontiguousarray(r).reshape(r.shape[0], math.prod(r.shape[1:-1]), 2)
    return _true_xy(flat, *_map_args(truth, module)).reshape(r.shape)


def _map_args(truth: CellTruth, module: int) -> tuple:
    """The truth's arrays for module `module`'s map, as `_map_points` takes them."""
    gc, gs = platen_linear(truth)
    return (truth.mod_scale[:, module], truth.b[:, module], gc, gs, truth.field_amp, truth.field_k,
            truth.field_phase, truth.tooth_phase[:, module], float(truth.tooth_amp), TWO_PI / truth.tooth_pitch)


@njit(cache=True)
def _map_points(rows, rx, ry, ms, b, gc, gs, amp, k, ph, tph, ta, w):
    """The map at N reported points (rx, ry), point j of trial rows[j]: (N, 2).
    numpy's arithmetic in numpy's order, without its temporaries. BLOCK points at
    a time: their sines' arguments first (the field's T terms per axis, then the
    tooth's), then their sines in one vectorized loop (twin.sincos), then the sums."""
    n, nt = rows.shape[0], amp.shape[2]
    per = 2 * nt + 2  # arguments per point: field terms (axis x, axis y), then the tooth x, y
    arg, sin = np.empty(BLOCK * per), np.empty(BLOCK * per)
    q = np.empty((BLOCK, 2))
    out = np.empty((n, 2))
    for lo in range(0, n, BLOCK):
        m = min(BLOCK, n - lo)
        for h in range(m):
            j, i = lo + h, rows[lo + h]
            qx = (1.0 + ms[i, 0]) * rx[j] + b[i, 0]
            qy = (1.0 + ms[i, 1]) * ry[j] + b[i, 1]
            q[h, 0], q[h, 1] = qx, qy
            o = h * per
            for t in range(nt):
                arg[o + 2 * t] = k[i, 0, t, 0] * qx + k[i, 0, t, 1] * qy + ph[i, 0, t]
                arg[o + 2 * t + 1] = k[i, 1, t, 0] * qx + k[i, 1, t, 1] * qy + ph[i, 1, t]
            arg[o + 2 * nt] = w * rx[j] + tph[i, 0]
            arg[o + 2 * nt + 1] = w * ry[j] + tph[i, 1]
        sin_into(arg[:m * per], sin[:m * per])
        for h in range(m):
            j, i, o = lo + h, rows[lo + h], h * per
            qx, qy = q[h, 0], q[h, 1]
            px = gc[i] * qx - gs[i] * qy
            py = gs[i] * qx + gc[i] * qy
            # smooth platen field, per axis: sum_t A sin(k . q + phase)
            for t in range(nt):
                px = px + amp[i, 0, t] * sin[o + 2 * t]
                py = py + amp[i, 1, t] * sin[o + 2 * t + 1]
            # the module's own microstepping error on its own reported coordinate
            out[j, 0] = px + ta * sin[o + 2 * nt]
            out[j, 1] = py + ta * sin[o + 2 * nt + 1]
    return out


@njit(cache=True)
def _true_xy(r, ms, b, gc, gs, amp, k, ph, tph, ta, w):
    """`_map_points` at every point of r (B, M, 2): a campaign calls it at every move's end."""
    nb, m = r.shape[0], r.shape[1]
    rows = np.empty(nb * m, np.int64)
    for i in range(nb):
        rows[i * m:(i + 1) * m] = i
    flat = r.reshape(nb * m, 2)
    return _map_points(rows, flat[:, 0].copy(), flat[:, 1].copy(), ms, b, gc, gs, amp, k, ph, tph, ta,
                       w).reshape(r.shape)


def _inverse_linear(gc: np.ndarray, gs: np.ndarray, mod_scale: np.ndarray) -> np.ndarray:
    """(B, 2, 2) the inverse of a module's linear map: the platen's linear part
    (`platen_linear`) times the module's own scale (mod_scale (B, 2)), in closed
    form (the adjugate over the determinant, cheaper than LAPACK's batched inverse
    for 2 x 2). It only steers the fixed point of `reported_for_true`: against
    LAPACK's, about 2.5% of that function's outputs move, by at most 2.3e-13 mm."""
    s = 1.0 + mod_scale
    a, b, c, d = gc * s[:, 0], -gs * s[:, 1], gs * s[:, 0], gc * s[:, 1]  # [[a, b], [c, d]]
    det = a * d - b * c
    return np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2) / det[:, None, None]


def reported_for_true(truth: CellTruth, module: int, p: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The oracle's inverse: the reported position at which module `module`'s
    tool (at `offset` from its axis) is truly at p, (B, 2). Fixed-point on
    true_xy with the platen's linear part as the Jacobian: the field and tooth
    slopes (< 0.013) are what is left, so each step gains about two digits."""
    inv = derived(truth, f"inverse_linear_{module}", lambda _phi, _scale, ms: _inverse_linear(
        *platen_linear(truth), ms), truth.phi, truth.scale, truth.mod_scale[:, module])
    p, offset = (np.ascontiguousarray(a, dtype=float) for a in np.broadcast_arrays(p, offset))
    return _reported_for_true(inv, p, offset, *_map_args(truth, module))


#: fixed-point steps of the oracle's inverse: from ~20 um off (field, tooth), 20 um * 0.013^4 < 1e-9 um
INVERSE_STEPS = 4


@njit(cache=True)
def _reported_for_true(inv, p, offset, ms, b, gc, gs, amp, k, ph, tph, ta, w):
    """Per trial: r = inv (p - offset) - b, then INVERSE_STEPS times r -= inv (map(r) +
    offset - p), numpy's arithmetic in its order (einsum's sum is a0 f0 + a1 f1); each
    step maps every trial's point at once (`_map_points`)."""
    n = p.shape[0]
    rows = np.arange(n)
    rx, ry = np.empty(n), np.empty(n)
    for i in range(n):
        t0, t1 = p[i, 0] - offset[i, 0], p[i, 1] - offset[i, 1]
        rx[i] = (inv[i, 0, 0] * t0 + inv[i, 0, 1] * t1) - b[i, 0]
        ry[i] = (inv[i, 1, 0] * t0 + inv[i, 1, 1] * t1) - b[i, 1]
    for _ in range(INVERSE_STEPS):
        xy = _map_points(rows, rx, ry, ms, b, gc, gs, amp, k, ph, tph, ta, w)
        for i in range(n):
            f0, f1 = (xy[i, 0] + offset[i, 0]) - p[i, 0], (xy[i, 1] + offset[i, 1]) - p[i, 1]
            rx[i] = rx[i] - (inv[i, 0, 0] * f0 + inv[i, 0, 1] * f1)
            ry[i] = ry[i] - (inv[i, 1, 0] * f0 + inv[i, 1, 1] * f1)
    out = np.empty(p.shape)
    out[:, 0], out[:, 1] = rx, ry
    return out
