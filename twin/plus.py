"""Beyond the paper, the gripper's side of a cycle ("informed_plus"): pick
again when the pass saw no peg, pass the peg again before descent (a slip in
the fingers shows; the passes in both directions are averaged), plan the target
with its covariance and the predicted probability of a miss, and measure again
while that probability is above the threshold. Batch operations on an
Executor; only the trials that need a step move for it (`Executor.only`)."""

from __future__ import annotations

import numpy as np

from .crossings import merge
from .executor import Executor
from .fits import combine, module_tooth, tooth_var
from .gripper import open_fingers
from .lsq import flagged, miss_probability
from .model import GRIPPER
from .state import TOOL_HELD
from .strategy import Op, _full, grip, pass_beams, pass_z, pass_zone, pick, sniff_hole

#: where a second pick tries, around the guess (mm): the guess is off by up to +-2 mm per
#: axis, so a miss is most likely towards a corner of that square
REPICK_OFFSETS_MM = np.array([[1.5, 1.5], [-1.5, 1.5], [-1.5, -1.5], [1.5, -1.5]])


def resniff(ex: Executor, hole_index: np.ndarray, hole: dict) -> Op:
    """A hole sniff that lost an edge, or whose circle does not fit its points within
    the sniffer's noise, is sniffed again (once), in those trials only."""
    sm = ex.model.sniffer_module
    lost = ex.live & ~hole["ok"]
    bad_fit = ex.live & hole["ok"] & ~hole.get("consistent", np.ones(ex.st.batch, dtype=bool))
    ex.flag("lost_reading", lost, "hole sniffing lost an edge point", "sniff again", module=sm)
    ex.flag("hole_residual", bad_fit, "the hole's edge points do not fit one circle", "sniff again", module=sm)
    again_mask = lost | bad_fit
    if not again_mask.any():
        return hole
    with ex.only(sm, again_mask):
        again = yield from sniff_hole(ex, hole_index, strict=False)
    return merge(hole, again, again_mask)


def repick(ex: Executor, peg: dict, stage: np.ndarray) -> Op:
    """The pass saw no peg: open, pick again at the guess plus an offset, pass again
    (up to `strategy.repick_limit` times), in those trials only."""
    for attempt in range(ex.sc.strategy.opt("repick_limit")):
        empty = ex.live & ~peg["seen"]
        if not empty.any():
            break
        ex.flag("pick_missed", empty, "the pass saw no peg: the pick missed", "pick again", module=GRIPPER)
        with ex.only(GRIPPER, empty):
            yield from grip(ex, False, "transport", "open on nothing")
            open_fingers(ex, into_bin=False)
            yield from pick(ex, offset=REPICK_OFFSETS_MM[attempt % len(REPICK_OFFSETS_MM)])
            ex.move(GRIPPER, z=pass_z(ex, TOOL_HELD), cat="transport")
            yield
            again = yield from pass_beams(ex, TOOL_HELD, "transport", then_xy=stage, strict=False)
        peg = merge(peg, again, empty)
    return peg


def _mahalanobis2(d: np.ndarray, cov: np.ndarray) -> np.ndarray:
    return np.einsum("bi,bij,bj->b", d, np.linalg.inv(cov), d)


def repass(ex: Executor, first: dict, stage: np.ndarray) -> Op:
    """Before descent, back through the beams along -y and again along +y. The +y
    re-pass is compared with the first pass (same direction, same readings' tooth
    error: only noise differs); beyond the 1 - `false_alarm_p` quantile of that
    difference's chi-square the peg has moved in the fingers and the first pass is
    dropped. The passes used are weighted so that each direction counts alike:
    hysteresis and latency cancel."""
    x, y0, _ = pass_zone(ex, TOOL_HELD)
    down = yield from pass_beams(ex, TOOL_HELD, "localization", then_xy=_full(ex, [x, y0 - 40.0]), strict=False,
                                 direction=-1.0)
    up = yield from pass_beams(ex, TOOL_HELD, "localization", then_xy=stage, strict=False)
    both = first["ok"] & up["ok"]
    d2 = _mahalanobis2(first["q"] - up["q"], first["cov_noise"] + up["cov_noise"])
    moved = ex.live & both & flagged(d2, np.full(d2.shape, 2), ex.sc.strategy.false_alarm_p)
    ex.flag("peg_moved", moved, f"the re-pass is {np.sqrt(d2[0]):.1f} sigma from the first pass: the peg "
            "moved in the fingers", "use the re-pass", float(np.sqrt(d2[0])), module=GRIPPER)
    lost = ex.live & ~(first["ok"] & down["ok"] & up["ok"])
    ex.flag("lost_reading", lost, "a pass came back short of six switches", "leave it out", module=GRIPPER)
    use_first = both & ~moved  # an unchecked first pass is not trusted either
    w_up1 = np.where(use_first, 1.0, 0.0) * first["ok"]
    w_up3 = up["ok"].astype(float)
    n_up = w_up1 + w_up3
    w_dn = down["ok"] * np.where(n_up > 0, n_up, 1.0)  # the -y pass weighs as much as the +y ones together
    return combine([first, down, up], [w_up1, w_dn, w_up3])


def plan(ex: Executor, peg: dict, hole: dict, c_s: dict) -> dict:
    """The target, in reported gripper coordinates, with its covariance and the
    predicted probability of a miss: C_g + (H - C_s) in each module's corrected
    coordinates; the covariance adds the three fits', what is left of the
    gripper's tooth error at the target, the repeatability of the final stop
    (nothing senses it) and the two modules' scale errors over H - C_s (all
    stated figures of the cell, none of them its truth)."""
    sc = ex.sc
    delta = hole["q"] - c_s["q"]
    t_q = peg["q"] + delta
    tg = module_tooth(ex, GRIPPER)
    target = t_q if tg is None else tg.invert(t_q)
    stop = (sc.modules.repeatability_um * 1e-3) ** 2
    scale = 2.0 * (sc.modules.scale_ppm * 1e-6) ** 2 / 3.0  # (s_g - s_s), each uniform +- scale
    cov = (peg["cov"] + hole["cov"] + c_s["cov"] + tooth_var(ex, tg) + stop * np.eye(2)
           + scale * np.einsum("bi,ij->bij", delta**2, np.eye(2)))
    p_miss = miss_probability(cov, ex.model.insert_margin_mm)
    return {"target": target, "cov": cov, "p_miss": p_miss}


def remeasure(ex: Executor, peg: dict, hole: dict, c_s: dict, stage: np.ndarray, ok: np.ndarray) -> Op:
    """While the predicted miss probability is above `strategy.miss_threshold`, pass
    the peg again both ways (up to `strategy.remeasure_limit` times), in those
    trials only; then plan the target."""
    sg = ex.sc.strategy
    p = plan(ex, peg, hole, c_s)
    for _ in range(sg.opt("remeasure_limit")):
        high = ex.live & ok & (p["p_miss"] > sg.miss_threshold)
        if not high.any():
            break
        ex.flag("remeasured", high, f"predicted miss probability {p['p_miss'][0]:.3f} is above "
                f"{sg.miss_threshold}", "pass the peg again", float(p["p_miss"][0]), module=GRIPPER, alarm=False)
        x, y0, _ = pass_zone(ex, TOOL_HELD)
        with ex.only(GRIPPER, high):
            down = yield from pass_beams(ex, TOOL_HELD, "localization", then_xy=_full(ex, [x, y0 - 40.0]),
                                         strict=False, direction=-1.0)
            up = yield from pass_beams(ex, TOOL_HELD, "localization", then_xy=stage, strict=False)
        more = combine([peg, combine([down, up])])
        peg = merge(peg, more, high & more["ok"])
        p = plan(ex, peg, hole, c_s)
    p["peg"] = peg
    return p
