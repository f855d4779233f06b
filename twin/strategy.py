"""The paper's strategy as batch operations on an Executor (section 3, and
twin-physics section 5). Each operation is a generator that yields after every
motion, so that two modules' operations can be interleaved on the simulated
clock (`twin.schedule`); `run` drives one to its end. The strategy reads only
the controller's view: reported positions, latched readings, its estimates."""

from __future__ import annotations

from collections.abc import Generator

import numpy as np

from .errors import InterlockError, StrategyError
from .executor import LEAVE, Executor
from .localize import BeamCalibration, cylinder_from_pass, cylinder_lsq, fit_line, hole_from_edges
from .model import GRIPPER, MODULES
from .search import spiral
from .state import HELD_NONE, HELD_PEG, HELD_PIN, TOOL_HELD, TOOL_SNIFFER, tool_module
from .truth import true_xy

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
    return tip_z - (ex.model.sniffer_dz if tool == TOOL_SNIFFER else 0.0)


def pass_z(ex: Executor, tool: int) -> float:
    return tool_z(ex, tool, ex.model.beam_z - ex.sc.strategy.pass_above_tip_mm)


def pass_zone(ex: Executor, tool: int) -> tuple[float, float, float]:
    """(module x, zone start y, zone end y) of a +y pass through the aperture."""
    cb, sg = ex.sc.crossbeam, ex.sc.strategy
    off = nominal_offset(ex, tool)
    x = cb.aperture_center_x_mm - off[0]
    return x, cb.m.through_mm[1] - sg.pass_approach_mm - off[1], cb.keepout_y_mm[1] - off[1]


def rise(ex: Executor, module: int, cat: str) -> Op:
    if np.any(ex.st.r[:, module, 2] < ex.sc.modules.safe_z_mm):
        ex.move(module, z=ex.sc.modules.safe_z_mm, cat=cat)
        yield


def grip(ex: Executor, close: bool, cat: str, what: str) -> Op:
    ex.dwell(GRIPPER, ex.sc.motion.gripper_s, cat, what)
    yield


def draw_grasp(ex: Executor) -> np.ndarray:
    """A three-finger grasp centres the part to within grasp_offset_mm (uniform in a disc)."""
    b = ex.st.batch
    r = ex.sc.peg.grasp_offset_mm * np.sqrt(ex.rng.uniform(0, 1, b))
    a = ex.rng.uniform(0, 2 * np.pi, b)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def latency_shift(ex: Executor, speed: float) -> float:
    """How far past the switch a reading is latched on average, mm, when the
    strategy compensates latency (beyond the paper); 0 when it does not."""
    if not ex.sc.strategy.latency_compensation:
        return 0.0
    return speed * 0.5 * (ex.lat[0] + ex.lat[1])


# ---- beam calibration (section 4) ------------------------------------------
def calibrate(ex: Executor, module: int = GRIPPER, points: int | None = None) -> Op:
    """Cross each beam perpendicularly at K points along the aperture with a
    known cylinder (the gripper holds the calibration pin; the sniffer uses its
    tip); each break/make midpoint is a point on the beam line; fit a line.
    The off-line step is supervised: injected reading drops are off while it runs."""
    ex.inject = False
    try:
        return (yield from _calibrate(ex, module, points))
    finally:
        ex.inject = True


def _calibrate(ex: Executor, module: int, points: int | None) -> Op:
    st, sc = ex.st, ex.sc
    cal = sc.calibration
    k = points or cal.points_per_beam
    tool = TOOL_HELD if module == GRIPPER else TOOL_SNIFFER
    if module == GRIPPER and np.any(st.held != HELD_NONE):
        raise InterlockError("calibration: the gripper must be empty to take the calibration pin")
    if module != GRIPPER and ex.model.fig3:
        raise InterlockError("calibration: with the sniffer on the gripper, calibrate with the gripper")
    yield from rise(ex, module, "setup")
    if module == GRIPPER:
        yield from grip(ex, True, "setup", "take calibration pin")
        st.held[:] = HELD_PIN
        st.grasp = draw_grasp(ex)
    z = pass_z(ex, tool)
    vp = sc.motion.pass_speed_mm_s
    # a coarse +y pass first: the unknown start offsets (+-5 mm) are larger than a
    # perpendicular crossing may safely travel inside the aperture
    x_c, y0, y1 = pass_zone(ex, tool)
    ex.move(module, xy=_full(ex, [x_c, y0]), cat="setup")
    yield
    ex.move(module, z=z, cat="setup")
    yield
    mv = ex.move(module, xy=_full(ex, [x_c, y1]), speed=vp, cat="setup")
    yield
    coarse = mv.beams[tool]
    if not coarse.valid.all():
        raise StrategyError("calibration: the coarse pass did not see all three beams")
    y_on = coarse.r_latch[..., 1].mean(axis=-1)  # (B, 3) reported y of each beam at x_c
    half = 6.0  # mm each side of the beam: clears the tool radius and the speed ramp
    xs = x_c + np.linspace(-0.5, 0.5, k) * cal.span_mm
    pts = np.zeros((st.batch, 3, k, 2))
    for j in range(3):
        th = ex.model.beam_angle_nom[j]
        n = np.array([-np.sin(th), np.cos(th)])
        for i, x in enumerate(xs):
            on = np.stack([np.full(st.batch, x), y_on[:, j] + np.tan(th) * (x - x_c)], axis=-1)
            ex.move(module, xy=on - half * n, cat="setup")
            yield
            mv = ex.move(module, xy=on + half * n, speed=vp, cat="setup")
            yield
            lat = mv.beams[tool]
            ok = lat.valid[:, j].all(axis=-1)
            if not ok.all():
                raise StrategyError(f"calibration: beam {'MNP'[j]} gave no break/make at x = {x:.1f} mm "
                                    f"in {int((~ok).sum())} trial(s)")
            pts[:, j, i] = lat.r_latch[:, j].mean(axis=1) - latency_shift(ex, vp) * n
    yield from rise(ex, module, "setup")
    angle = np.zeros((st.batch, 3))
    point = np.zeros((st.batch, 3, 2))
    rms = np.zeros((st.batch, 3))
    for j in range(3):
        angle[:, j], point[:, j], rms[:, j] = fit_line(pts[:, j])
    result = BeamCalibration(angle, point, rms)
    st.estimates["calibration"] = result
    bump = sc.faults.beam_bump_mrad
    if bump:  # an injected fault: beam N knocked after it was measured (the world changes)
        ex.truth.beam_angle[:, 1] += bump * 1e-3
        ex.emit({"type": "fault", "t_s": float(ex.now()[0]), "what": "beam N knocked", "mrad": bump})
    st.hidden["calibration"] = (module, st.grasp.copy() if module == GRIPPER else ex.truth.sniffer_offset)
    if module == GRIPPER:
        yield from grip(ex, False, "setup", "put back calibration pin")
        st.held[:] = HELD_NONE
    yield from home(ex, module, "setup")
    ex.emit({"type": "calibration", "t_s": float(ex.now()[0]), "module": MODULES[module], "points": k})
    return result


def _calibration(ex: Executor) -> BeamCalibration:
    cal = ex.st.estimates.get("calibration")
    if cal is None:
        raise InterlockError("the beams are not calibrated: run a beam calibration first")
    return cal


# ---- Algorithm 1: localize a cylinder ----------------------------------------
def pass_beams(ex: Executor, tool: int, cat: str, then_xy=None, v_out: float = 0.0) -> Op:
    """Pass `tool` through the beams along +y at pass height and speed without
    stopping; returns the Algorithm 1 estimate. The module enters the zone at
    speed from wherever it is and leaves towards `then_xy` (default: just past)."""
    sc = ex.sc
    cal = _calibration(ex)
    module = tool_module(ex.model, tool)
    x, y0, y1 = pass_zone(ex, tool)
    vp = sc.motion.pass_speed_mm_s
    if tool == TOOL_HELD and sc.motion.peg_pass_speed_mm_s is not None:
        vp = sc.motion.peg_pass_speed_mm_s
    z = pass_z(ex, tool)
    here = ex.st.r[:, module]
    if np.any(np.abs(here[:, 2] - z) > 1e-9):
        yield from rise(ex, module, "transport")
        ex.move(module, xy=_full(ex, [x, y0 - 40.0]), cat="transport")
        yield
        ex.move(module, z=z, cat="transport")
        yield
    ex.move(module, xy=_full(ex, [x, y0]), v1=vp, cat=cat)
    yield
    mv = ex.move(module, xy=_full(ex, [x, y1]), speed=vp, v0=vp, v1=vp, cat=cat)
    yield
    lat = mv.beams[tool]
    ok = lat.valid.all(axis=(1, 2))
    if ex.st.batch == 1 and not ok[0]:
        raise StrategyError("the pass saw fewer than six beam switches: is a part held, "
                            "and does the aperture see it?")
    if sc.strategy.cylinder_fit == "lsq":
        n_dot_u = np.abs(np.cos(ex.model.beam_angle_nom))  # the pass is along +y
        lat_sd = (ex.lat[1] - ex.lat[0]) / np.sqrt(12.0) * vp * n_dot_u
        sigma = np.sqrt(0.5 * ex.sig_beam**2 + 0.5 * lat_sd**2)  # a midpoint of two readings
        r = lat.r_latch.copy()
        r[..., 1] -= latency_shift(ex, vp)
        est = cylinder_lsq(r, cal, sigma)
        # three lines, two unknowns: a residual far above the readings' noise means
        # the lines are not where the calibration put them (a knocked beam) or a bad reading
        est["consistent"] = est["residual_rms"] < 5.0 * float(np.max(sigma))
    else:
        y_latch = lat.r_latch[..., 1] - latency_shift(ex, vp)
        est = cylinder_from_pass(y_latch, np.full(ex.st.batch, x), cal)
    est["ok"] = ok
    target = _full(ex, [x, y1 + 20.0]) if then_xy is None else then_xy
    ex.move(module, xy=target, speed=None, v0=vp, v1=v_out, cat="transport" if then_xy is not None else cat)
    yield
    return est


def localize_sniffer(ex: Executor) -> Op:
    est = yield from pass_beams(ex, TOOL_SNIFFER, "setup")
    module = ex.model.sniffer_module
    yield from rise(ex, module, "setup")
    ex.st.estimates["sniffer"] = est
    return est


# ---- Algorithm 2: localize a hole ------------------------------------------------
def sniff_hole(ex: Executor, hole: np.ndarray, guess: np.ndarray | None = None) -> Op:
    """Go to the assumed hole location at standoff; spiral if the spot does not
    read HOLE; then Fig. 6: P0 (leave along -x), P1 (leave along +x), the chord's
    midpoint, P2 (leave along +y), P3 (leave along -y); equations 5-6."""
    sc, st = ex.sc, ex.st
    module = ex.model.sniffer_module
    if guess is None:
        guess = ex.model.holes_nom[hole]
    c_s = st.estimates.get("sniffer")
    centre = guess - nominal_offset(ex, TOOL_SNIFFER)
    if c_s is not None:  # relative to the cross-beam: removes the module's and the tip's unknown offsets
        rel = np.stack([c_s["x"], c_s["y"]], axis=-1) + (guess - ex.model.crossing_nom)
        centre = np.where(c_s["ok"][:, None], rel, centre)
    yield from rise(ex, module, "sniffer_travel")
    ex.move(module, xy=centre, cat="sniffer_travel")
    yield
    ex.move(module, z=tool_z(ex, TOOL_SNIFFER, sc.fixture.plate_top_mm + sc.sniffer.standoff_mm),
            cat="sniffer_travel")
    yield
    found, hit = spiral(ex, module, centre, "sniffing")
    if np.any(hit & ~found):  # grazed the edge: search again from where it stopped
        found, _ = spiral(ex, module, st.r[:, module, :2].copy(), "sniffing", active=hit & ~found)
    yield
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
    ok = found & f0 & f1 & f2 & f3
    est = hole_from_edges(p0, p1, p2, p3)
    edges = [p0, p1, p2, p3]
    if sc.strategy.hole_pattern == "two_diameters":
        # beyond the paper: x from a second diameter through the centre found, not
        # from the first chord (short when the search enters near the top or bottom)
        ex.move(module, xy=np.where(ok[:, None], est["centre"], st.r[:, module, :2]), speed=v, cat="sniffing")
        yield
        f4, p4 = ex.move_until(module, [-1.0, 0.0], span, v, LEAVE, "sniffing")
        yield
        f5, p5 = ex.move_until(module, [1.0, 0.0], span, v, LEAVE, "sniffing")
        yield
        ok &= f4 & f5
        est["centre"] = np.stack([0.5 * (p4[:, 0] + p5[:, 0]), est["centre"][:, 1]], axis=-1)
        est["diameter"] = 0.5 * (est["diameter"] + np.abs(p5[:, 0] - p4[:, 0]))
        edges += [p4, p5]
    yield from rise(ex, module, "sniffer_travel")
    if st.batch == 1 and not ok[0]:
        raise StrategyError("hole sniffing lost the edge: an edge point was not found")
    est.update(ok=ok, hole=hole, edges=np.stack(edges, axis=1))
    return est


# ---- pick, transport, insert -------------------------------------------------------
def pick(ex: Executor) -> Op:
    sc, st = ex.sc, ex.st
    if np.any(st.held != HELD_NONE):
        raise InterlockError("pick: the gripper already holds something")
    if np.any(st.pegs_left <= 0):
        raise InterlockError("pick: the parts bin is empty")
    yield from rise(ex, GRIPPER, "transport")
    ex.move(GRIPPER, xy=ex.truth.bin_pick, cat="transport")  # the operator-taught pick point
    yield
    ex.move(GRIPPER, z=sc.bin.pick_tip_z_mm, cat="transport", skip=frozenset({"tray"}))
    yield
    yield from grip(ex, True, "transport", "grasp peg")
    st.held[:] = HELD_PEG
    st.grasp = draw_grasp(ex)
    st.pegs_left -= 1
    ex.emit({"type": "pick", "t_s": float(ex.now()[0]), "pegs_left": int(st.pegs_left[0])})


def insert(ex: Executor, hole: np.ndarray, target: np.ndarray) -> Op:
    """Dead-reckoning insertion at `target` (B, 2) reported gripper xy; the outcome
    rule of twin-physics section 6; a failed descent stops on the plate."""
    sc, st, m = ex.sc, ex.st, ex.model
    rows = np.arange(st.batch)
    if np.any(st.held != HELD_PEG):
        raise InterlockError("insert: the gripper holds no peg")
    if np.any(st.filled[rows, hole]):
        raise InterlockError(f"insert: hole {int(hole[0])} is already filled")
    top = sc.fixture.plate_top_mm
    if np.any(st.r[:, GRIPPER, 2] < top + 1.0):
        yield from rise(ex, GRIPPER, "transport")
    ex.move(GRIPPER, xy=target, cat="transport")
    yield
    ex.move(GRIPPER, z=top + 1.0, cat="transport")
    yield
    peg = true_xy(ex.truth, GRIPPER, st.r[:, GRIPPER, :2]) + st.eps[:, GRIPPER] + st.grasp
    miss = peg - ex.truth.holes[rows, hole]
    e = np.linalg.norm(miss, axis=-1)
    ok = e <= m.insert_margin
    z_end = np.where(ok, top - sc.insertion.depth_mm, top)
    ex.move(GRIPPER, z=z_end, cat="transport", skip=frozenset({"plate"}))
    yield
    st.filled[rows, hole] |= ok
    ex.emit({"type": "insertion", "t_s": float(ex.now()[0]), "hole": int(hole[0]), "inserted": bool(ok[0]),
             "radial_error_um": float(e[0] * 1e3), "margin_um": m.insert_margin * 1e3,
             "miss_um": [float(v * 1e3) for v in miss[0]]})
    if np.any(ok):
        yield from grip(ex, False, "transport", "release peg")
        st.held = np.where(ok, HELD_NONE, st.held)
    yield from rise(ex, GRIPPER, "transport")
    return {"inserted": ok, "radial_error": e, "miss": miss}


def home(ex: Executor, module: int, cat: str) -> Op:
    yield from rise(ex, module, cat)
    home_xy = (ex.sc.modules.gripper if module == GRIPPER else ex.sc.modules.sniffer).home_mm
    ex.move(module, xy=_full(ex, home_xy), cat=cat)
    yield
