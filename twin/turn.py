"""The gripper's theta axis (twin-physics section 8): turning the held part about
the gripper's axis, for prismatic parts.

The controller commands a reported angle; the axis truly turns by that times
(1 + its scale error), and settles with a fresh repeatability error at each
stop. The part turns with the fingers, so a part held off the gripper's axis
(the grasp offset) is carried round it: 0.3 mm x 0.1 rad = 30 um, more than the
clearance. A turn is refused where the part would sweep through something: the
cross-beam's heads and beams (no beam event is computed for a turning part,
so a turn at beam height inside the cross-beam is refused, not guessed at),
the fixture plate, the parts tray.
"""

from __future__ import annotations

import numpy as np

from . import motion
from .errors import InterlockError
from .events import Interrupted, Turn
from .executor import Executor
from .gripper import emit_grasp
from .model import GRIPPER, MODULES
from .state import TOOL_HELD, tool_tip_z

DEG = np.pi / 180.0


def sweep_radius(ex: Executor) -> np.ndarray:
    """(B,) how far from the gripper's axis the held part reaches, mm (truth)."""
    st, m = ex.st, ex.model
    part = m.peg_circumradius_mm if m.polygon else m.peg_radius_mm
    return np.linalg.norm(st.grasp, axis=1) + part


def check_turn(ex: Executor, moving: np.ndarray) -> None:
    """Refuse (per trial in a campaign, else raise) turns in the trials of `moving`
    whose part would sweep into the cross-beam, the plate or the tray."""
    st, sc, tr = ex.st, ex.sc, ex.truth
    cb, fx = sc.crossbeam, sc.fixture
    axis = st.p_true[:, GRIPPER] + st.eps[:, GRIPPER]
    rad = sweep_radius(ex)
    tip = tool_tip_z(ex.model, st, TOOL_HELD, st.r[:, GRIPPER, 2])
    lo, hi = axis - rad[:, None], axis + rad[:, None]

    def over(c, half):
        return np.all((hi > c - half) & (lo < c + half), axis=1)

    ylo, yhi = cb.keepout_y_mm
    box_c = np.array([cb.aperture_center_x_mm, 0.5 * (ylo + yhi)])
    box_h = np.array([cb.keepout_half_x_mm, 0.5 * (yhi - ylo)])
    plate = tr.holes.mean(axis=1)
    for mask, why, what in (
            (over(box_c, box_h) & (tip < cb.head_clear_z_mm), "cross-beam",
             f"a turning part below z {cb.head_clear_z_mm} mm inside the cross-beam would sweep its heads or "
             "beams: turn it above them or beyond them"),
            (over(plate, np.asarray(fx.plate_half_size_mm)) & (tip < fx.plate_top_mm - 1e-9), "fixture plate",
             "a turning part below the fixture plate's top would sweep into it"),
            (over(tr.bin_pick, 30.0) & (tip < sc.bin.tray_top_mm - 1e-9), "parts tray",
             "a turning part below the tray's top would sweep into it")):
        hit = mask & moving
        if hit.any():
            ex.fail(hit, f"turn: {why}", InterlockError, f"turn: {what}")


def turn(ex: Executor, to_rad, cat: str) -> None:
    """Turn the gripper's theta axis to the reported angle `to_rad` (scalar or (B,)), rad."""
    st, mo = ex.st, ex.sc.modules
    b = st.batch
    th0 = st.theta[:, 0].copy()
    target = np.broadcast_to(np.asarray(to_rad, dtype=float), (b,))
    moving = ex.moving(GRIPPER) & (target != th0)
    check_turn(ex, moving)
    moving &= ex.moving(GRIPPER)
    th1 = np.where(moving, target, th0)
    r0, r1 = np.zeros((b, 3)), np.zeros((b, 3))
    r0[:, 0], r1[:, 0] = th0 / DEG, th1 / DEG  # a profile in deg, deg/s, deg/s^2
    seg = motion.plan(r0, r1, mo.theta_speed_deg_s, mo.theta_accel_deg_s2)
    t0 = st.clock[:, GRIPPER].copy()
    ex.emit(Turn(float(t0[0]), MODULES[GRIPPER], float(th0[0] / DEG), float(th1[0] / DEG),
                 float(seg.duration[0]), cat))
    dur = seg.duration
    interrupted = None
    if ex.pacer is not None:
        try:
            ex.pacer.until(float(t0[0] + dur[0]))
        except Interrupted as stop:  # stopped partway: where the profile had got to
            interrupted = max(stop.t_s, float(t0[0]))
            s = np.minimum(motion.s_at(seg, np.array([interrupted]) - t0), seg.length)
            th1 = np.where(moving, th0 + np.sign(th1 - th0) * s * DEG, th0)
            dur = np.array([interrupted]) - t0
    true1 = th1 * (1.0 + ex.truth.theta_scale) + ex.rng.standard_normal(b) * mo.theta_repeatability_mrad * 1e-3
    true1 = np.where(moving, true1, st.theta[:, 1])
    d = true1 - st.theta[:, 1]  # the part turns with the fingers, about the gripper's axis
    c, s = np.cos(d), np.sin(d)
    g = st.grasp
    st.grasp = np.stack([c * g[:, 0] - s * g[:, 1], s * g[:, 0] + c * g[:, 1]], axis=-1)
    st.theta = np.stack([th1, true1], axis=-1)
    spent = np.where(moving, dur + ex.sc.motion.settle_s, 0.0)
    st.clock[:, GRIPPER] = t0 + spent
    ex.spent[cat] += spent
    if moving[0]:
        emit_grasp(ex)
    if interrupted is not None:
        ex.stopped(GRIPPER, interrupted)
