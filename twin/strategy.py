"""The paper's strategy as batch operations on an Executor (section 3, and
twin-physics section 5). Each operation is a generator that yields after every
motion, so that two modules' operations can be interleaved on the simulated
clock (`twin.schedule`); `run` drives one to its end. The strategy reads only
the controller's view: reported positions, latched readings, its estimates."""

from __future__ import annotations

from collections.abc import Generator

import numpy as np

from .errors import InterlockError, StrategyError
from .events import Insertion, Pick
from .executor import LEAVE, Executor
from .fits import combine, hole_estimate, latency_shift, module_tooth, pass_reading_var, tooth_var
from .gripper import close_on_peg, emit_grasp, open_fingers, release_where
from .localize import BeamCalibration, cylinder_from_pass, cylinder_lsq, hole_from_edges
from .model import GRIPPER
from .outcome import insertion_outcome
from .prism_fit import prism_estimate
from .search import search_hole
from .state import HELD_NONE, HELD_PEG, TOOL_HELD, TOOL_SNIFFER, tool_module, tools_on

Op = Generator[object, None, object]


def run(op: Op):
    """Drive one operation to its end; return its result."""
    try:
        while True:
            next(op)
    except StopIteration as done:
        return done.value


def _full(ex: Executor, v) -> np.ndarray:
    return np.broadcast_to(np.asarray(v, dtype=float), (ex.st.batch, 2)).copy()


def nominal_offset(ex: Executor, tool: int) -> np.ndarray:
    """What the controller assumes for a tool's offset from its module axis."""
    sn = ex.sc.sniffer
    return np.asarray(sn.gripper_offset_mm) if (tool == TOOL_SNIFFER and ex.model.fig3) else np.zeros(2)


def tool_z(ex: Executor, tool: int, tip_z: float) -> float:
    """Module z that puts the tool's tip at tip_z."""
    return tip_z - (ex.model.sniffer_dz_mm if tool == TOOL_SNIFFER else 0.0)


def pass_z(ex: Executor, tool: int) -> float:
    return tool_z(ex, tool, ex.model.beam_z_mm - ex.sc.strategy.pass_above_tip_mm)


def pass_zone(ex: Executor, tool: int) -> tuple[float, float, float]:
    """(module x, zone start y, zone end y) of a +y pass through the aperture. The
    zone ends where every tool of the module has left the beam heads' keepout (in
    Fig. 3 the sniffer trails the peg by 40 mm and must clear it too)."""
    cb, sg = ex.sc.crossbeam, ex.sc.strategy
    off = nominal_offset(ex, tool)
    x = cb.aperture_center_x_mm - off[0]
    trailing = min(nominal_offset(ex, t)[1] for t in tools_on(ex.model, tool_module(ex.model, tool)))
    return x, cb.m.through_mm[1] - sg.pass_approach_mm - off[1], cb.keepout_y_mm[1] - trailing


def rise(ex: Executor, module: int, cat: str) -> Op:
    if np.any(ex.st.r[:, module, 2] < ex.sc.modules.safe_z_mm):
        ex.move(module, z=ex.sc.modules.safe_z_mm, cat=cat)
        yield


def grip(ex: Executor, close: bool, cat: str, what: str) -> Op:
    ex.dwell(GRIPPER, ex.sc.motion.gripper_s, cat, what)
    yield


def _calibration(ex: Executor) -> BeamCalibration:
    cal = ex.st.estimates.get("calibration")
    if cal is None:
        raise InterlockError("the beams are not calibrated: run a beam calibration first")
    return cal


# ---- Algorithm 1: localize a cylinder ----------------------------------------
def pass_beams(ex: Executor, tool: int, cat: str, then_xy=None, v_out: float = 0.0, strict: bool = True,
               direction: float = 1.0, prior=None) -> Op:
    """Pass `tool` through the beams along +y (direction -1: along -y) at pass
    height and speed without stopping; returns the Algorithm 1 estimate, with
    `ok` (all six switches) and `seen` (any switch: a part was there). A gripper
    pass that sees nothing tells the controller its fingers are empty. The module
    enters the zone at speed from wherever it is and leaves towards `then_xy`
    (default: just past). `strict`: a batch of one raises StrategyError when the
    pass is incomplete. With tooth correction the readings are corrected first,
    and the estimate is in the module's corrected coordinates (`q`) too. A held
    prism's estimate has its angle too (`twin.prism_strategy`); `prior` (phi0 (B,),
    sd): the angle the controller expects it at."""
    sc = ex.sc
    cal = _calibration(ex)
    module = tool_module(ex.model, tool)
    x, y0, y1 = pass_zone(ex, tool)
    if direction < 0:
        y0, y1 = y1, y0
    vp = sc.motion.pass_speed_mm_s
    if tool == TOOL_HELD and sc.motion.peg_pass_speed_mm_s is not None:
        vp = sc.motion.peg_pass_speed_mm_s
    z = pass_z(ex, tool)
    here = ex.st.r[:, module]
    if np.any(np.abs(here[:, 2] - z) > 1e-9):
        yield from rise(ex, module, "transport")
        ex.move(module, xy=_full(ex, [x, y0 - direction * 40.0]), cat="transport")
        yield
        ex.move(module, z=z, cat="transport")
        yield
    ex.move(module, xy=_full(ex, [x, y0]), v1=vp, cat=cat)
    yield
    mv = ex.move(module, xy=_full(ex, [x, y1]), speed=vp, v0=vp, v1=vp, cat=cat)
    yield
    lat = mv.beams[tool]
    ok = lat.valid.all(axis=(1, 2))
    seen = lat.valid.any(axis=(1, 2))
    if tool == TOOL_HELD:  # the fingers closed on nothing: the pass shows it
        learned = ex.moving(module) & ~seen & (ex.st.gripped != HELD_NONE)
        ex.st.gripped = np.where(learned, HELD_NONE, ex.st.gripped)
        if learned.any():
            emit_grasp(ex)
    if strict and ex.st.batch == 1 and not ok[0]:
        raise StrategyError("the pass saw fewer than six beam switches: is a part held, "
                            "and does the aperture see it?")
    tooth = module_tooth(ex, module)
    if tool == TOOL_HELD and ex.model.polygon:  # a prism: its pose (section 8), `prior` an expected angle
        est = prism_estimate(ex, lat, cal, vp, direction, prior)
    elif sc.strategy.opt("cylinder_fit") == "lsq":
        sigma = np.sqrt(0.5 * pass_reading_var(ex, vp))  # a midpoint of two readings
        r = lat.r_latch.copy()
        r[..., 1] -= direction * latency_shift(ex, vp)
        est = cylinder_lsq(r if tooth is None else tooth.apply(r), cal, sigma)
        # three lines, two unknowns: a residual far above the readings' noise means
        # the lines are not where the calibration put them (a knocked beam) or a bad reading
        est["consistent"] = est["residual_rms"] < 5.0 * float(np.max(sigma))
        est["chi2"] = 3.0 * est["residual_rms"] ** 2 / max(float(np.mean(sigma**2)), 1e-12)
        est["q"] = np.stack([est["x"], est["y"]], axis=-1)
        est["cov_noise"] = est["cov"]
        est["cov"] = est["cov"] + tooth_var(ex, tooth)
        if tooth is not None:
            est["x"], est["y"] = tooth.invert(est["q"]).T
    else:
        y_latch = lat.r_latch[..., 1] - direction * latency_shift(ex, vp)
        est = cylinder_from_pass(y_latch, np.full(ex.st.batch, x), cal)
    est["ok"], est["seen"] = ok, seen
    target = _full(ex, [x, y1 + direction * 20.0]) if then_xy is None else then_xy
    ex.move(module, xy=target, speed=None, v0=vp, v1=v_out, cat="transport" if then_xy is not None else cat)
    yield
    return est



def localize_sniffer_by_passes(ex: Executor) -> Op:
    """Algorithm 1 for the sniffer tip: one +y pass (or, both directions on, a pass
    each way); the estimate is kept for every later cycle."""
    if ex.sc.strategy.opt("both_directions"):
        est = yield from two_way_pass(ex, TOOL_SNIFFER, "setup")
    else:
        est = yield from pass_beams(ex, TOOL_SNIFFER, "setup")
    module = ex.model.sniffer_module
    yield from rise(ex, module, "setup")
    ex.st.estimates["sniffer"] = est
    return est



def two_way_pass(ex: Executor, tool: int, cat: str, then_xy=None, v_out: float = 0.0) -> Op:
    """A pass along +y and one back along -y, averaged: hysteresis and latency,
    which push each midpoint along the motion, cancel."""
    x, y0, _ = pass_zone(ex, tool)
    up = yield from pass_beams(ex, tool, cat, strict=False)
    down = yield from pass_beams(ex, tool, cat, then_xy=_full(ex, [x, y0 - 40.0]), strict=False, direction=-1.0)
    return combine([up, down])


# ---- Algorithm 2: localize a hole ------------------------------------------------
def approach_hole(ex: Executor, hole: np.ndarray, guess: np.ndarray | None = None) -> Op:
    """Go to the assumed location of `hole` (B,) at standoff and spiral if the spot
    does not read HOLE there. Returns (found, searched), (B,) each. The assumed
    location is the controller's guess relative to the cross-beam frame C
    (`state.guess_holes_c`), or `guess` (B, 2), a position on the drawing."""
    sc, st = ex.sc, ex.st
    module = ex.model.sniffer_module
    rows = np.arange(st.batch)
    from_c = st.guess_holes_c[rows, hole] if guess is None else guess - ex.model.crossing_nom_mm
    c_s = st.estimates.get("sniffer")
    # before the sniffer knows C, only the drawing says where C is
    centre = ex.model.crossing_nom_mm + from_c - nominal_offset(ex, TOOL_SNIFFER)
    if c_s is not None:  # relative to the cross-beam: removes the module's and the tip's unknown offsets
        rel = np.stack([c_s["x"], c_s["y"]], axis=-1) + from_c
        centre = np.where(c_s["ok"][:, None], rel, centre)
    yield from rise(ex, module, "sniffer_travel")
    ex.move(module, xy=centre, cat="sniffer_travel")
    yield
    ex.move(module, z=tool_z(ex, TOOL_SNIFFER, sc.fixture.plate_top_mm + sc.sniffer.standoff_mm),
            cat="sniffer_travel")
    yield
    searched = st.sniff < 0  # the guess did not land in a hole: the spiral runs
    found = search_hole(ex, module, centre, "sniffing")
    yield
    return found, searched


def fig6_edges(ex: Executor, module: int) -> Op:
    """Fig. 6 from inside a hole: P0 (leave along -x), P1 (leave along +x), the chord's
    midpoint, P2 (leave along +y), P3 (leave along -y). Returns ((P0..P3), found)."""
    sc, st = ex.sc, ex.st
    v, span = sc.motion.sniff_speed_mm_s, sc.strategy.edge_search_mm
    f0, p0 = ex.move_until(module, [-1.0, 0.0], span, v, LEAVE, "sniffing")
    yield
    f1, p1 = ex.move_until(module, [1.0, 0.0], span, v, LEAVE, "sniffing")
    yield
    here = st.r[:, module, :2]
    mid_x = np.where(f0 & f1, 0.5 * (p0[:, 0] + p1[:, 0]), here[:, 0])  # no chord: stay (flagged below)
    ex.move(module, xy=np.stack([mid_x, here[:, 1]], axis=-1), speed=v, cat="sniffing")
    yield
    f2, p2 = ex.move_until(module, [0.0, 1.0], span, v, LEAVE, "sniffing")
    yield
    f3, p3 = ex.move_until(module, [0.0, -1.0], span, v, LEAVE, "sniffing")
    yield
    return (p0, p1, p2, p3), f0 & f1 & f2 & f3


def sniff_hole(ex: Executor, hole: np.ndarray, guess: np.ndarray | None = None, strict: bool = True) -> Op:
    """Go to the assumed hole location at standoff; spiral if the spot does not
    read HOLE; then Fig. 6: P0 (leave along -x), P1 (leave along +x), the chord's
    midpoint, P2 (leave along +y), P3 (leave along -y); equations 5-6.

    The assumed location is the controller's guess of the hole, relative to the
    cross-beam frame C (`state.guess_holes_c`), or `guess` (B, 2): a position on
    the drawing, taken relative to the drawing's C."""
    sc, st = ex.sc, ex.st
    module = ex.model.sniffer_module
    found, searched = yield from approach_hole(ex, hole, guess)
    (p0, p1, p2, p3), ok = yield from fig6_edges(ex, module)
    v, span = sc.motion.sniff_speed_mm_s, sc.strategy.edge_search_mm
    ok &= found
    est = hole_from_edges(p0, p1, p2, p3)
    edges = [p0, p1, p2, p3]
    pattern = sc.strategy.opt("hole_pattern")
    if pattern == "two_diameters":
        # beyond the paper: x from a second diameter through the centre found, not
        # from the first chord (short when the search enters near the top or bottom)
        ex.move(module, xy=np.where(ok[:, None], est["centre"], st.r[:, module, :2]), speed=v, cat="sniffing")
        yield
        f4, p4 = ex.move_until(module, [-1.0, 0.0], span, v, LEAVE, "sniffing")
        yield
        f5, p5 = ex.move_until(module, [1.0, 0.0], span, v, LEAVE, "sniffing")
        yield
        ok &= f4 & f5
        edges += [p4, p5]
    elif pattern == "circle":
        # beyond the paper: more diameters through the centre found, every point in one fit
        extra = (sc.strategy.hole_edge_points - 4) // 2
        c0 = np.where(ok[:, None], est["centre"], st.r[:, module, :2])
        for i in range(extra):
            a = (i + 0.5) * np.pi / extra
            u = np.array([np.cos(a), np.sin(a)])
            ex.move(module, xy=c0, cat="sniffing")
            yield
            fa, pa = ex.move_until(module, u, span, v, LEAVE, "sniffing")
            yield
            fb, pb = ex.move_until(module, -u, span, v, LEAVE, "sniffing")
            yield
            ok &= fa & fb
            edges += [pa, pb]
    yield from rise(ex, module, "sniffer_travel")
    if strict and st.batch == 1 and not ok[0]:
        raise StrategyError("hole sniffing lost the edge: an edge point was not found")
    pts = np.stack(edges, axis=1)
    est = hole_estimate(ex, pts, pattern)
    est.update(ok=ok, hole=hole, edges=pts, searched=searched)
    return est





# ---- pick, transport, insert -------------------------------------------------------
def gripper_at_c(ex: Executor) -> np.ndarray | None:
    """(B, 2) the gripper's reported position at which its axis is at C's origin, as
    the controller knows it (to within the grasp offset of the tool it measured
    with), or None before the gripper has been localized against C: by the
    calibration pin's crossings, the Fig. 3 sniffer's tip pass, or a peg pass."""
    est = ex.st.estimates
    cal = est.get("calibration")
    if cal is not None and cal.module == GRIPPER:
        return cal.crossing
    sn = est.get("sniffer")
    if ex.model.fig3 and sn is not None:  # the tip at C means the axis at C plus the tip's nominal offset
        return np.stack([sn["x"], sn["y"]], axis=-1) + nominal_offset(ex, TOOL_SNIFFER)
    peg = est.get("peg")
    if peg is not None:
        return np.stack([peg["x"], peg["y"]], axis=-1)
    return None


def pick_point(ex: Executor) -> tuple[np.ndarray, str]:
    """Where the gripper goes to pick (reported xy, (B, 2)), and how it knows: from
    C and the guess of the pick point, or, before it knows C, the drawing's pick point."""
    c_g = gripper_at_c(ex)
    if c_g is None:
        return np.broadcast_to(ex.model.bin_pick_nom_mm, (ex.st.batch, 2)).copy(), "drawing"
    return c_g + ex.st.guess_pick_c, "cross-beam"


def pick(ex: Executor, offset=None) -> Op:
    """Go to the guessed pick point (plus `offset`, mm), down into the tray, close the
    fingers. Whether a peg was caught the controller learns only from the next pass."""
    sc, st = ex.sc, ex.st
    if np.any(st.gripped[ex.moving(GRIPPER)] != HELD_NONE):
        raise InterlockError("pick: the gripper already holds something")
    if np.any(st.pegs_left[ex.moving(GRIPPER)] <= 0):
        raise InterlockError("pick: the parts bin is empty")
    target, aimed = pick_point(ex)
    if offset is not None:
        target = target + offset
    yield from rise(ex, GRIPPER, "transport")
    ex.move(GRIPPER, xy=target, cat="transport")
    yield
    ex.move(GRIPPER, z=sc.bin.pick_tip_z_mm, cat="transport", skip=frozenset({"tray"}))
    yield
    yield from grip(ex, True, "transport", "grasp peg")
    caught = close_on_peg(ex)
    ex.emit(Pick(float(st.clock[0, GRIPPER]), int(st.pegs_left[0]), aimed, bool(caught[0])))


def put_back(ex: Executor) -> Op:
    """Return what the gripper holds to the bin, at the guessed pick point."""
    if np.any(ex.st.gripped[ex.live] == HELD_NONE):
        raise InterlockError("put back: the gripper holds nothing")
    target, _ = pick_point(ex)
    yield from rise(ex, GRIPPER, "transport")
    ex.move(GRIPPER, xy=target, cat="transport")
    yield
    ex.dwell(GRIPPER, ex.sc.motion.gripper_s, "transport", "release into bin")
    open_fingers(ex, into_bin=True)
    yield


def insert(ex: Executor, hole: np.ndarray, target: np.ndarray, attempt: np.ndarray | None = None) -> Op:
    """Dead-reckoning insertion at `target` (B, 2) reported gripper xy; the outcome
    rule of twin-physics section 6; a failed descent stops on the plate. Trials
    not in `attempt` (their sensing failed: nothing is inserted blind) stay put."""
    sc, st = ex.sc, ex.st
    rows = np.arange(st.batch)
    attempt = ex.live.copy() if attempt is None else attempt & ex.live
    if np.any(st.gripped[attempt] != HELD_PEG):
        raise InterlockError("insert: the gripper holds no peg")
    full = st.filled[rows, hole] & attempt
    if np.any(full):
        raise InterlockError(f"insert: hole {int(hole[np.flatnonzero(full)[0]])} is already filled")
    top = sc.fixture.plate_top_mm
    if np.any(st.r[:, GRIPPER, 2] < top + 1.0):
        yield from rise(ex, GRIPPER, "transport")
    here = st.r[:, GRIPPER].copy()
    ex.move(GRIPPER, xy=np.where(attempt[:, None], target, here[:, :2]), cat="transport")
    yield
    ex.move(GRIPPER, z=np.where(attempt, top + 1.0, here[:, 2]), cat="transport")
    yield
    out = insertion_outcome(ex, hole)
    ok = out["inserted"] & attempt
    z_end = np.where(ok, top - sc.insertion.depth_mm, np.where(attempt, top, here[:, 2]))
    ex.move(GRIPPER, z=z_end, cat="transport", skip=frozenset({"plate"}))
    yield
    st.filled[rows, hole] |= ok
    if attempt[0]:
        e, miss = out["radial_error"], out["miss"]
        ex.emit(Insertion(float(ex.now()[0]), int(hole[0]), bool(ok[0]), radial_error_um=float(e[0] * 1e3),
                          margin_um=ex.model.insert_margin_mm * 1e3, miss_um=[float(v * 1e3) for v in miss[0]]))
    if np.any(ok):
        yield from grip(ex, False, "transport", "release peg")
        release_where(ex, ok)
    yield from rise(ex, GRIPPER, "transport")
    return {"inserted": ok, "radial_error": out["radial_error"], "miss": out["miss"], "attempted": attempt,
            "holding": out["holding"], **{k: out[k] for k in ("angle_error", "overlap") if k in out}}


def home(ex: Executor, module: int, cat: str) -> Op:
    yield from rise(ex, module, cat)
    home_xy = (ex.sc.modules.gripper if module == GRIPPER else ex.sc.modules.sniffer).home_mm
    ex.move(module, xy=_full(ex, home_xy), cat=cat)
    yield
