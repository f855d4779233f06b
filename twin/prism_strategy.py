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

from .executor import LEAVE, Executor
from .fits import sniff_sigma
from .model import GRIPPER
from .polygon import wrap_symmetric
from .prism_fit import polygon_hole_lsq
from .strategy import Op, approach_hole, fig6_edges, pass_beams, rise
from .turn import turn

#: where on each wall the spot aims, as a fraction of the wall's length from its middle
PROBE_AT = 0.25


def probe_targets(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two points on every wall of the shape (part frame): (P, 2) and each one's wall (P,)."""
    nxt = np.roll(vertices, -1, axis=0)
    mid, along = 0.5 * (vertices + nxt), nxt - vertices
    pts = np.concatenate([mid - PROBE_AT * along, mid + PROBE_AT * along])
    walls = np.concatenate([np.arange(len(vertices))] * 2)
    return pts, walls


def sniff_polygon_hole(ex: Executor, hole: np.ndarray, strict: bool = True) -> Op:
    """Localize a polygonal hole: centre and angle in the sniffer's reported frame."""
    sc, st, m = ex.sc, ex.st, ex.model
    module = m.sniffer_module
    found, searched = yield from approach_hole(ex, hole)
    (p0, p1, p2, p3), ok = yield from fig6_edges(ex, module)
    ok &= found
    rough = np.stack([0.5 * (p0[:, 0] + p1[:, 0]), 0.5 * (p2[:, 1] + p3[:, 1])], axis=-1)
    rough = np.where(ok[:, None], rough, st.r[:, module, :2])
    v, span = sc.motion.sniff_speed_mm_s, sc.strategy.edge_search_mm
    targets, walls = probe_targets(m.peg_poly_mm)
    edges = []
    for t in targets:
        ex.move(module, xy=rough, cat="sniffing")  # back to the centre at full speed: nothing to read
        yield
        f, p = ex.move_until(module, t / np.linalg.norm(t), span, v, LEAVE, "sniffing")
        yield
        ok &= f
        edges.append(p)
    yield from rise(ex, module, "sniffer_travel")
    if strict and st.batch == 1 and not ok[0]:
        from .errors import StrategyError
        raise StrategyError("hole sniffing lost the edge: a wall point was not found")
    pts = np.stack(edges, axis=1)
    est = polygon_hole_lsq(pts, walls, m.peg_poly_mm, rough, sniff_sigma(ex))
    est.update(ok=ok & np.isfinite(est["phi"]), hole=hole, edges=pts, searched=searched)
    return est


def square_to_hole(ex: Executor, peg: dict, hole_est: dict, stage: np.ndarray) -> Op:
    """Turn the peg to the hole's angle (strategy.turn); returns the estimate to insert
    with (the second pass's, for "before_pass"). The gripper is at `stage`, clear of
    the cross-beam, at pass height, after the first pass."""
    sc, st, m = ex.sc, ex.st, ex.model
    how = sc.strategy.turn
    if how == "none":
        return peg
    need = wrap_symmetric(hole_est["phi"] - peg["phi"], m.peg_symmetry)  # the least turn the shape allows
    need = np.where(peg["ok"] & hole_est["ok"], need, 0.0)
    target = st.theta[:, 0] + need
    turn(ex, target, "localization")
    yield
    if how == "after_pass":
        return peg
    # the angle the turn should have given, to the first pass's sigma and the axis's own errors
    mo = sc.modules
    sd = np.sqrt(peg["phi_sd"] ** 2 + (mo.theta_repeatability_mrad * 1e-3) ** 2 + (mo.theta_scale_ppm * 1e-6
                                                                                    * np.abs(need)) ** 2)
    prior = (peg["phi"] + need, float(np.max(np.where(peg["ok"], sd, 0.0))))
    yield from rise(ex, GRIPPER, "localization")
    again = yield from pass_beams(ex, 0, "localization", then_xy=stage, strict=False, prior=prior)
    return again
