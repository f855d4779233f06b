"""The strategy for prismatic parts (twin-physics section 8), beside the paper's
for cylinders: a polygonal hole sniffed edge by edge, the peg's pose (x, y and
angle) from its passes, and the turn that squares it to the hole.

Sniffing: from inside the hole (the spiral, as for a round one), Fig. 6's
chords give a rough centre; from there the spot leaves the hole towards two
points on every wall (a quarter of the wall's length either side of its middle,
of the shape the controller knows from CAD), and a least-squares fit of the
known shape gives the centre, the angle and one common offset of every wall
(the clearance, the chamfer and the sniffer's hysteresis, which the controller
does not know).

The peg: turning it about the gripper's axis carries its grasp offset round
(0.3 mm x 0.1 rad = 30 um), so with `strategy.turn = "before_pass"` a first pass
measures its angle, the gripper turns it to the hole's (the least turn the
shape's symmetry allows) clear of the cross-beam, and a second pass measures
the pose it inserts with, the commanded turn a prior on its angle. "after_pass"
turns after its one pass and inserts with that pass's position; "none" inserts
at whatever angle the grasp gave.
"""

from __future__ import annotations

import numpy as np

from .errors import StrategyError
from .executor import LEAVE, Executor
from .fits import sniff_sigma
from .model import GRIPPER
from .polygon import centroid, rotate, wrap_symmetric
from .prism_fit import polygon_hole_lsq
from .strategy import Op, approach_hole, fig6_edges, pass_beams, rise
from .turn import turn

#: where on each wall the spot aims, as a fraction of the wall's length from its middle
PROBE_AT = 0.25
#: a wall fit whose residual is above this many sigmas of an edge point probes again, and is then not used
RESIDUAL_SIGMAS = 5.0


def probe_targets(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two points on every wall of the shape (part frame): (P, 2) and each one's wall (P,)."""
    nxt = np.roll(vertices, -1, axis=0)
    mid, along = 0.5 * (vertices + nxt), nxt - vertices
    pts = np.concatenate([mid - PROBE_AT * along, mid + PROBE_AT * along])
    walls = np.concatenate([np.arange(len(vertices))] * 2)
    return pts, walls


def sniff_polygon_hole(ex: Executor, hole: np.ndarray, strict: bool = True) -> Op:
    """Localize a polygonal hole: centre and angle in the sniffer's reported frame."""
    st, m = ex.st, ex.model
    module = m.sniffer_module
    found, searched = yield from approach_hole(ex, hole)
    (p0, p1, p2, p3), ok = yield from fig6_edges(ex, module)
    ok &= found
    rough = np.stack([0.5 * (p0[:, 0] + p1[:, 0]), 0.5 * (p2[:, 1] + p3[:, 1])], axis=-1)
    rough = np.where(ok[:, None], rough, st.r[:, module, :2])
    sigma = sniff_sigma(ex)
    targets, walls = probe_targets(m.peg_poly_mm)
    # the chords' midpoints are near the shape's centroid, not its axis: the probes aim as from there
    mid = centroid(m.peg_poly_mm)
    pts, found = yield from _probe_walls(ex, module, rough, np.zeros(st.batch), targets - mid, ex.moving(module))
    ok &= found
    # a probe may still meet another wall than the one it aims at (a shape far from centred): the fit
    # says so, and those trials probe again, from the fitted centre and angle
    est = polygon_hole_lsq(pts, walls, m.peg_poly_mm, rough - mid, sigma)
    again = ok & ~(est["residual_rms"] < RESIDUAL_SIGMAS * sigma)
    if again.any():
        with ex.only(module, again):
            pts2, found2 = yield from _probe_walls(ex, module, est["centre"], est["phi"], targets, again)
        est2 = polygon_hole_lsq(pts2, walls, m.peg_poly_mm, est["centre"], sigma)
        pts = np.where(again[:, None, None], pts2, pts)
        est = _where_rows(again, est2, est)
        ok &= ~again | found2
    ok &= np.isfinite(est["phi"]) & (est["residual_rms"] < RESIDUAL_SIGMAS * sigma)
    yield from rise(ex, module, "sniffer_travel")
    if strict and st.batch == 1 and not ok[0]:
        raise StrategyError("hole sniffing lost the edge: a wall point was not found, or the walls found do "
                            "not fit the part's shape")
    est.update(ok=ok, hole=hole, edges=pts, searched=searched)
    return est


def _probe_walls(ex: Executor, module: int, centre: np.ndarray, angle: np.ndarray, targets: np.ndarray,
                 live: np.ndarray) -> Op:
    """From `centre` (B, 2), the spot leaves the hole towards each target (the shape's
    frame, turned by `angle` (B,)): the wall points (B, P, 2) and whether all were found."""
    v, span = ex.sc.motion.sniff_speed_mm_s, ex.sc.strategy.edge_search_mm
    found = live.copy()
    edges = []
    for t in targets:
        aim = rotate(t[None], angle)[:, 0]  # (B, 2)
        ex.move(module, xy=centre, cat="sniffing")  # back to the centre at full speed: nothing to read
        yield
        f, p = ex.move_until(module, aim / np.linalg.norm(aim, axis=-1, keepdims=True), span, v, LEAVE,
                             "sniffing")
        yield
        found &= f
        edges.append(p)
    return np.stack(edges, axis=1), found


def square_to_hole(ex: Executor, peg: dict, hole_est: dict, stage: np.ndarray) -> Op:
    """Turn the peg to the hole's angle (strategy.turn); returns the estimate to insert
    with (the second pass's, for "before_pass"). The gripper is at `stage`, clear of
    the cross-beam, at pass height, after the first pass."""
    sc, st, m = ex.sc, ex.st, ex.model
    how = sc.strategy.turn
    act = peg["ok"] & hole_est["ok"] & ex.moving(GRIPPER)  # a peg measured, a hole found
    if how == "none" or not act.any():
        return peg
    need = np.where(act, wrap_symmetric(hole_est["phi"] - peg["phi"], m.peg_symmetry), 0.0)  # the least turn
    with ex.only(GRIPPER, act):
        turn(ex, st.theta[:, 0] + need, "localization")
    yield
    if how == "after_pass":  # the controller takes its commanded turn as done
        return {**peg, "phi": peg["phi"] + need}
    # the angle the turn should have given, to the first pass's sigma and the axis's own errors
    mo = sc.modules
    sd = np.sqrt(peg["phi_sd"] ** 2 + (mo.theta_repeatability_mrad * 1e-3) ** 2
                 + (mo.theta_scale_ppm * 1e-6 * np.abs(need)) ** 2)
    prior = (peg["phi"] + need, max(float(np.max(sd[act])), 1e-5))
    with ex.only(GRIPPER, act):
        yield from rise(ex, GRIPPER, "localization")
        again = yield from pass_beams(ex, 0, "localization", then_xy=stage, strict=False, prior=prior)
    return _where_rows(act, again, peg)


def _where_rows(mask: np.ndarray, new: dict, old: dict) -> dict:
    """An estimate whose trials in `mask` (B,) are `new`'s and the others `old`'s (a key
    `old` lacks, or shaped otherwise, is `new`'s)."""
    return {k: np.where(mask.reshape((-1,) + (1,) * (np.ndim(v) - 1)), v, old[k])
            if isinstance(v, np.ndarray) and k in old and np.shape(old[k]) == v.shape else v
            for k, v in new.items()}
