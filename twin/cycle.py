"""One insertion cycle (twin-physics section 5, sequencing), batch-first.

Informed strategy, sniffer on its own module (paper Fig. 1): the sniffer
module sniffs the hole and parks while the gripper picks the peg and carries
it through the cross-beam (localizing it without stopping) to a staging point;
the gripper then inserts at C_g + (H_s - C_s). With the sniffer on the gripper
(Fig. 3) the same steps run in series on one module. The baseline inserts at
the nominal hole position with no sensing at all.

The two modules' operations are generators interleaved by simulated clock, so
the viewer and the pacer see them in time order; a campaign runs the very same
code on a batch of thousands.
"""

from __future__ import annotations

import numpy as np

from . import motion
from .crossings import checked_setup, localize_sniffer
from .errors import TwinError
from .events import Wait
from .executor import Executor
from .faults import slip_peg
from .model import GRIPPER, SNIFFER
from .plus import remeasure, repass, repick, resniff
from .prism_strategy import sniff_polygon_hole, square_to_hole
from .state import TOOL_HELD
from .strategy import home, insert, pass_beams, pass_z, pick, rise, run, sniff_hole

WAIT = object()  # yielded by an operation that needs the other module to finish first


def schedule(ex: Executor, procs: dict[int, object]) -> None:
    """Run module -> generator pairs, always advancing the module that is
    earliest on the simulated clock. A generator that yields WAIT resumes when
    every other one has finished, at the later of the two clocks (the gap is
    booked as `wait`)."""
    live = dict(procs)
    waiting: set[int] = set()
    while live:
        ready = [m for m in live if m not in waiting or len(live) == 1]
        mod = min(ready, key=lambda m: float(ex.st.clock[0, m]))
        if mod in waiting:  # the other one is done: catch up with its clock
            waiting.discard(mod)
            other = 1 - mod
            gap = np.maximum(ex.st.clock[:, other] - ex.st.clock[:, mod], 0.0)
            ex.st.clock[:, mod] += gap
            ex.spent["wait"] += gap
            ex.emit(Wait(float(ex.st.clock[0, mod] - gap[0]), ("gripper", "sniffer")[mod], float(gap[0])))
        try:
            req = next(live[mod])
        except StopIteration:
            del live[mod]
            continue
        if req is WAIT:
            waiting.add(mod)


def _gripper_side(ex: Executor, hole: np.ndarray, shared: dict):
    sc, st, m = ex.sc, ex.st, ex.model
    if m.fig3:  # one module: sniff before the pick (a held peg would reach the plate)
        shared["hole"] = yield from sniff_hole(ex, hole)
    yield from pick(ex)
    ex.move(GRIPPER, z=pass_z(ex, TOOL_HELD), cat="transport")
    yield
    stage = m.holes_nom_mm[hole] - [0.0, sc.strategy.stage_before_hole_mm]
    t_a = st.clock[:, GRIPPER].copy()
    r_a = st.r[:, GRIPPER].copy()
    peg = yield from pass_beams(ex, TOOL_HELD, "transport", then_xy=stage, strict=False)
    # what the pass cost: the route through the zone against going straight at full speed
    r_s = r_a.copy()
    r_s[:, :2] = stage
    direct = motion.plan(r_a, r_s, sc.motion.xy_speed_mm_s, sc.motion.xy_accel_mm_s2).duration
    overhead = np.maximum(st.clock[:, GRIPPER] - t_a - direct - sc.motion.settle_s, 0.0)
    ex.spent["transport"] -= overhead
    ex.spent["localization"] += overhead
    sg = sc.strategy
    if sg.opt("repick_limit"):
        peg = yield from repick(ex, peg, stage)
    if m.polygon:  # a prism: square it to the hole, whose angle the sniffer must have measured first
        yield WAIT
        peg = yield from square_to_hole(ex, peg, shared["hole"], stage)
    slip_peg(ex)  # an injected fault, if any: the peg moves in the fingers after it was measured
    if sg.opt("peg_repass") and "q" in peg:
        peg = yield from repass(ex, peg, stage)
    if not m.fig3 and not m.polygon:
        yield WAIT  # the sniffer must have sniffed and parked
    h, c_s = shared["hole"], st.estimates["sniffer"]
    # a trial whose sensing failed is not trusted: nothing is inserted blind
    ok = h["ok"] & peg["ok"] & c_s["ok"]
    if all("q" in e for e in (h, c_s, peg)):
        shared["plan"] = yield from remeasure(ex, peg, h, c_s, stage, ok)
        peg, target = shared["plan"]["peg"], shared["plan"]["target"]
    else:
        delta = h["centre"] - np.stack([c_s["x"], c_s["y"]], axis=-1)
        target = np.stack([peg["x"], peg["y"]], axis=-1) + delta
    if sg.opt("fault_checks"):  # a measurement flagged and not measured again is not inserted on
        ok &= peg.get("consistent", True) & h.get("consistent", True) & c_s.get("consistent", True)
    shared["peg"] = peg
    if st.batch > 1 or peg["ok"][0]:  # (an interactive pass that saw no peg measured nothing)
        st.estimates["peg"] = peg
    shared["reason"] = sensing_failures(c_s, h, peg, sg.opt("fault_checks"))
    target = np.where(ok[:, None], target, m.holes_nom_mm[hole])
    shared["target"] = target
    shared["outcome"] = yield from insert(ex, hole, target, attempt=ok)
    yield from home(ex, GRIPPER, "transport")


def sensing_failures(c_s: dict, hole: dict, peg: dict, checks: bool = False) -> np.ndarray:
    """(B,) object: why the controller would not insert, as it sees it ("" = it does).
    `checks`: a fit that fails its residual check is a reason too (fault checks on)."""
    reason = np.full(peg["ok"].shape, "", dtype=object)
    flagged = lambda e: ~np.asarray(e.get("consistent", True)) & np.full(peg["ok"].shape, checks)  # noqa: E731
    for mask, why in ((flagged(peg), "peg pass fails its residual check"),
                      (flagged(hole), "hole fit fails its residual check"),
                      (flagged(c_s), "sniffer localization fails its residual check"),
                      (~peg["ok"] & peg["seen"], "peg pass incomplete"),
                      (~peg["seen"], "no peg in the pass (pick missed)"),
                      (~hole["ok"], "hole sniffing failed"),
                      (~c_s["ok"], "sniffer localization failed")):
        reason[mask] = why  # the last that applies wins: the earliest step that failed
    return reason


def _sniffer_side(ex: Executor, hole: np.ndarray, shared: dict):
    checks = ex.sc.strategy.opt("fault_checks")
    if ex.model.polygon:
        shared["hole"] = yield from sniff_polygon_hole(ex, hole)
        yield from home(ex, SNIFFER, "sniffer_travel")
        return
    h = yield from sniff_hole(ex, hole, strict=not checks)
    if checks:
        h = yield from resniff(ex, hole, h)
    shared["hole"] = h
    yield from home(ex, SNIFFER, "sniffer_travel")


def _baseline(ex: Executor, hole: np.ndarray, shared: dict):
    yield from pick(ex)
    yield from rise(ex, GRIPPER, "transport")
    target = ex.model.holes_nom_mm[hole].copy()  # the drawing's hole position, taken as reported
    shared["target"] = target
    shared["reason"] = np.full(ex.st.batch, "", dtype=object)  # it senses nothing, so it never declines
    shared["outcome"] = yield from insert(ex, hole, target)
    yield from home(ex, GRIPPER, "transport")


def setup(ex: Executor) -> None:
    """Once per cell: the sniffer's localization (reused by every later cycle)."""
    ex.sync()
    run(localize_sniffer(ex))
    if ex.sc.strategy.opt("fault_checks") and "consistent" in ex.st.estimates["sniffer"]:
        checked_setup(ex, lambda: run(localize_sniffer(ex)))
    if not ex.model.fig3:
        run(home(ex, SNIFFER, "setup"))


def insertion_cycle(ex: Executor, hole: np.ndarray) -> dict:
    """One full cycle into `hole` (B,). Returns the shared results: estimates,
    target, outcome, and the time split (s, (B,) each)."""
    st = ex.st
    kind = ex.sc.strategy.kind
    if kind != "baseline" and "sniffer" not in st.estimates:
        setup(ex)
    ex.sync()
    for k in list(ex.spent):
        ex.spent[k] = np.zeros(st.batch)
    t0 = st.clock[:, GRIPPER].copy()
    shared: dict = {}
    if kind == "baseline":
        schedule(ex, {GRIPPER: _baseline(ex, hole, shared)})
    elif ex.model.fig3:
        schedule(ex, {GRIPPER: _gripper_side(ex, hole, shared)})
    else:
        schedule(ex, {SNIFFER: _sniffer_side(ex, hole, shared), GRIPPER: _gripper_side(ex, hole, shared)})
    total = st.clock[:, GRIPPER] - t0
    sp = ex.spent
    serial_sniff = sp["sniffing"] if ex.model.fig3 else 0.0  # on the gripper's own timeline
    shared["cycle_s"] = {
        "total": total,
        "sniffing": sp["sniffing"].copy(),
        "localization": sp["localization"].copy(),
        "transport": total - sp["localization"] - sp["wait"] - serial_sniff,
        "wait": sp["wait"].copy(),
    }
    if "outcome" not in shared:
        raise TwinError("the cycle ended without an insertion")
    return shared
