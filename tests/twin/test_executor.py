"""The executor (twin.executor) and its spiral motion (twin.spiral): refusals,
repeatability at stops, the simulated clock, sensing moves that stop on a
reading, and the sniffer's and the beams' state after a move. Units: mm, s."""

from __future__ import annotations

import numpy as np
import pytest

from twin.errors import InterlockError, StrategyError
from twin.executor import ENTER, LEAVE, Executor
from twin.model import GRIPPER, SNIFFER, compile_model
from twin.scenario import Scenario, apply_overrides, validate
from twin.search import spiral_vertices
from twin.spiral import spiral
from twin.state import HELD_PEG, TOOL_HELD, TOOL_SNIFFER, initial_state
from twin.strategy import pass_z, pass_zone
from twin.truth import draw, reported_for_true, true_xy

NOISELESS = {
    "crossbeam.edge_noise_um": 0.0, "sniffer.edge_noise_um": 0.0, "modules.repeatability_um": 0.0,
    "modules.pass_jitter_um": 0.0, "crossbeam.latency_min_us": 0.0, "crossbeam.latency_max_us": 0.0,
    "crossbeam.hysteresis_um": 0.0, "sniffer.hysteresis_um": 0.0,
}
STANDOFF_Z = 12.0  # sniffer tip 2 mm above the plate's top


def start(n: int = 4, seed: int = 1, per_trial: bool = False, **over):
    model = compile_model(validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), over)))
    rng = np.random.default_rng(seed)
    truth = draw(model, rng, n)
    st = initial_state(model, truth, rng)
    return model, truth, st, Executor(model, truth, st, rng, per_trial=per_trial)


def trapezoid_s(length: float, vmax: float, a: float) -> float:
    """Duration of a rest-to-rest move that reaches vmax (independent of twin.motion)."""
    return length / vmax + vmax / a


def sniffer_over(ex, truth, true_xy_target, z: float = STANDOFF_Z) -> np.ndarray:
    """Move the sniffer so that its tip is truly at the target; returns the reported xy."""
    r = reported_for_true(truth, SNIFFER, true_xy_target, truth.sniffer_offset)
    ex.move(SNIFFER, xy=r)
    ex.move(SNIFFER, z=z)
    return r


def spot_at(truth, reported_xy):
    """True position of the sniffer's spot at reported xy (B, ..., 2), without eps."""
    off = truth.sniffer_offset.reshape((truth.batch,) + (1,) * (reported_xy.ndim - 2) + (2,))
    return true_xy(truth, SNIFFER, reported_xy) + off


def search_spiral(model) -> np.ndarray:
    sg = model.scenario.strategy
    return spiral_vertices(sg.spiral_pitch_mm, sg.spiral_max_radius_mm, sg.spiral_step_mm)


# ---- refusals ----------------------------------------------------------------------------------
def same(st, before, names=("r", "p_true", "eps", "clock"), rows=slice(None)) -> None:
    for name in names:
        np.testing.assert_array_equal(getattr(st, name)[rows], getattr(before, name)[rows], err_msg=name)


def test_per_trial_refusals_stand_still_while_the_others_move():
    _, _, st, ex = start(per_trial=True)
    ex.refuse(np.array([False, True, False, False]), "by hand")
    before = st.copy()
    target = np.array([[400.0, 330.0], [400.0, 330.0], [30.0, 330.0], [420.0, 330.0]])
    ex.move(GRIPPER, xy=target)  # trial 2 would leave the platen: refused, where it was
    ex.move(GRIPPER, z=60.0)
    assert list(st.refused) == ["", "by hand", "off the platen", ""]
    same(st, before, ("r", "p_true", "eps"), [1, 2])
    np.testing.assert_array_equal(st.r[[0, 3], GRIPPER], [[400.0, 330.0, 60.0], [420.0, 330.0, 60.0]])
    ex.refuse(np.ones(4, bool), "later")  # the first reason stands
    assert list(st.refused) == ["later", "by hand", "off the platen", "later"]


def test_interactive_interlock_raises_and_nothing_moves():
    _, _, st, ex = start()
    before = st.copy()
    with pytest.raises(InterlockError, match="off the .* platen"):
        ex.move(GRIPPER, xy=np.array([[400.0, 330.0], [30.0, 330.0], [400.0, 330.0], [400.0, 330.0]]))
    same(st, before)
    assert (st.refused == "").all()


def test_fail_raises_interactively_and_refuses_per_trial():
    mask = np.array([True, False, True, False])
    _, _, st, ex = start()
    with pytest.raises(StrategyError, match="lost it"):
        ex.fail(mask, "step", StrategyError, "lost it")
    ex.fail(np.zeros(4, bool), "step", StrategyError, "nothing failed")  # no trial: no error
    st.refuse(np.array([True, False, True, False]), "x")
    ex.fail(mask, "step", StrategyError, "lost it")  # only trials already refused: no error either
    _, _, st, ex = start(per_trial=True)
    ex.fail(mask, "step", StrategyError, "lost it")
    assert list(st.refused) == ["step", "", "step", ""] and list(ex.live) == [False, True, False, True]


def test_check_moves_checks_each_step_from_where_the_last_ends_and_moves_nothing():
    model, truth, st, ex = start(n=1)
    st.held[:] = HELD_PEG  # the peg's tip at the gripper's height
    before = st.copy()
    ex.check_moves(GRIPPER, [("z", 5.0)])  # at home, going low hits nothing
    over_plate = reported_for_true(truth, GRIPPER, truth.holes.mean(axis=1), st.grasp)
    ex.check_moves(GRIPPER, [("xy", over_plate)])
    with pytest.raises(InterlockError, match="fixture plate"):
        ex.check_moves(GRIPPER, [("xy", over_plate), ("z", 5.0)])
    same(st, before)


# ---- repeatability and the clock ---------------------------------------------------------------------
def test_only_a_settled_xy_stop_draws_a_new_repeatability_offset():
    _, _, st, ex = start(n=2000)
    ex.move(GRIPPER, xy=np.array([400.0, 330.0]))
    eps = st.eps[:, GRIPPER].copy()
    assert abs(eps.std() / 2e-3 - 1.0) < 0.05 and abs(eps.mean()) < 2e-4  # sigma 2 um per axis
    ex.move(GRIPPER, z=50.0)  # a z-only move leaves the xy forcer, and its eps, where they were
    np.testing.assert_array_equal(st.eps[:, GRIPPER], eps)
    np.testing.assert_array_equal(st.eps[:, SNIFFER], 0.0)  # the other module never stopped
    ex.move(GRIPPER, xy=np.array([400.0, 400.0]), v1=50.0)  # still moving at the end: no settled stop
    np.testing.assert_array_equal(st.eps[:, GRIPPER], 0.0)
    ex.move(GRIPPER, xy=np.array([400.0, 430.0]), v0=50.0)
    assert np.corrcoef(st.eps[:, GRIPPER, 0], eps[:, 0])[0, 1] < 0.1  # drawn afresh
    assert abs(st.eps[:, GRIPPER].std() / 2e-3 - 1.0) < 0.05


def test_the_clock_advances_by_the_motion_and_the_settle():
    sc = Scenario().motion
    _, _, st, ex = start(n=2)
    ex.move(GRIPPER, xy=np.array([400.0, 330.0]))  # 100 mm at 300 mm/s, 2000 mm/s^2
    t_xy = trapezoid_s(100.0, sc.xy_speed_mm_s, sc.xy_accel_mm_s2) + sc.settle_s
    np.testing.assert_allclose(st.clock[:, GRIPPER], t_xy, rtol=1e-12)
    ex.move(GRIPPER, z=30.0, cat="other")  # 50 mm at 50 mm/s, 500 mm/s^2
    t_z = trapezoid_s(50.0, sc.z_speed_mm_s, sc.z_accel_mm_s2) + sc.settle_s
    np.testing.assert_allclose(st.clock[:, GRIPPER], t_xy + t_z, rtol=1e-12)
    ex.move(GRIPPER, z=80.0, settle=False)
    np.testing.assert_allclose(st.clock[:, GRIPPER], t_xy + 2 * t_z - sc.settle_s, rtol=1e-12)
    np.testing.assert_allclose(ex.spent["transport"], t_xy + t_z - sc.settle_s, rtol=1e-12)
    np.testing.assert_array_equal(st.clock[:, SNIFFER], 0.0)  # each module on its own clock
    ex.dwell(SNIFFER, 0.3, "other", "grip")
    np.testing.assert_allclose(ex.spent["other"], t_z + 0.3, rtol=1e-12)
    ex.sync()
    np.testing.assert_array_equal(st.clock[:, SNIFFER], st.clock[:, GRIPPER])


# ---- sensing moves -------------------------------------------------------------------------------
def test_the_spot_reads_a_hole_only_at_its_standoff():
    model, truth, st, ex = start(**NOISELESS)
    sniffer_over(ex, truth, truth.holes[:, 1], z=20.0)
    assert (st.sniff == -1).all()  # 8 mm above the plate: no reading
    assert not ex.in_range(np.array([13.5])).any() and ex.in_range(np.array([11.0, 13.0])).all()
    ex.move(SNIFFER, z=STANDOFF_Z)
    assert (st.sniff == 1).all()
    ex.move(SNIFFER, z=20.0)
    assert (st.sniff == -1).all()


def test_move_until_stops_past_the_leave_reading_by_the_braking_distance():
    """Noiseless: the reading is latched where the spot truly crosses r_eff, and the
    module brakes from there at the acceleration limit (10 mm/s: 25 um further)."""
    model, truth, st, ex = start(**NOISELESS)
    r0 = sniffer_over(ex, truth, truth.holes[:, 1])
    t0 = st.clock[:, SNIFFER].copy()
    v, a = 10.0, model.scenario.motion.xy_accel_mm_s2
    found, reading = ex.move_until(SNIFFER, [1.0, 0.0], 20.0, v, LEAVE, "sniffing")
    assert found.all() and (st.sniff == -1).all()
    np.testing.assert_allclose(np.linalg.norm(spot_at(truth, reading) - truth.holes[:, 1], axis=-1),
                               model.hole_r_eff_mm, atol=1e-8)
    np.testing.assert_allclose(reading[:, 1], r0[:, 1], atol=1e-12)
    np.testing.assert_allclose(st.r[:, SNIFFER, :2] - reading, np.tile([v**2 / (2 * a), 0.0], (4, 1)), atol=1e-9)
    travel = st.r[:, SNIFFER, 0] - r0[:, 0]
    np.testing.assert_allclose(st.clock[:, SNIFFER] - t0, travel / v + v / a + model.scenario.motion.settle_s,
                               rtol=1e-9)
    np.testing.assert_allclose(ex.spent["sniffing"], st.clock[:, SNIFFER] - t0, rtol=1e-12)
    # back in along -x: an ENTER reading stops it just inside the same edge
    found, back = ex.move_until(SNIFFER, [-1.0, 0.0], 20.0, v, ENTER, "sniffing")
    assert found.all() and (st.sniff == 1).all()
    np.testing.assert_allclose(back, reading, atol=1e-8)  # no hysteresis: the same edge
    r1 = sniffer_over(ex, truth, truth.holes[:, 1] + [15.0, 0.0])  # on the surface between two holes
    found, _ = ex.move_until(SNIFFER, [0.0, 1.0], 5.0, v, LEAVE, "sniffing")
    assert not found.any()  # nothing to leave: the whole length
    np.testing.assert_allclose(st.r[:, SNIFFER, :2], r1 + [0.0, 5.0], atol=1e-12)


def test_a_vertical_move_breaks_and_remakes_a_beam():
    """The flat 3 mm sniffer tip lowered onto beam M 1 mm off its line breaks it when
    its tip reaches the beam's height, and remakes it rising; 1.6 mm off, never."""
    model, truth, st, ex = start(n=2, **NOISELESS)
    th = truth.beam_angle[:, 0]
    n = np.stack([-np.sin(th), np.cos(th)], -1)
    on_m = truth.beam_point[:, 0] + np.array([[1.0], [1.6]]) * n
    sniffer_over(ex, truth, on_m, z=80.0)
    lat = ex.move(SNIFFER, z=model.beam_z_mm - 2.0).beams[TOOL_SNIFFER]
    assert list(lat.valid[:, 0, 0]) == [True, False] and not lat.valid[:, 1:].any()
    np.testing.assert_allclose(lat.s[0, 0, 0], 80.0 - model.beam_z_mm, atol=1e-9)
    assert list(st.blocked[:, TOOL_SNIFFER, 0]) == [True, False]
    lat = ex.move(SNIFFER, z=80.0).beams[TOOL_SNIFFER]
    assert list(lat.valid[:, 0, 1]) == [True, False] and not lat.valid[:, 0, 0].any()
    np.testing.assert_allclose(lat.s[0, 0, 1], 2.0, atol=1e-9)
    assert not st.blocked.any()


def test_a_vertical_move_beyond_the_beams_heads_breaks_nothing():
    """Beams are light only between their heads: the sniffer lowered through beam
    height on beam M's line produced past the cross-beam's span breaks nothing, as
    a move in xy there would not; on the line inside the span it breaks M."""
    model, truth, st, ex = start(n=2, **NOISELESS)
    cb = model.scenario.crossbeam
    th = truth.beam_angle[:, 0]
    along = np.stack([np.cos(th), np.sin(th)], -1)
    x = np.array([[cb.aperture_center_x_mm - cb.keepout_half_x_mm - 30.0], [cb.aperture_center_x_mm]])
    on_m = truth.beam_point[:, 0] + (x - truth.beam_point[:, 0, :1]) / along[:, :1] * along
    sniffer_over(ex, truth, on_m, z=80.0)
    lat = ex.move(SNIFFER, z=model.beam_z_mm - 2.0).beams[TOOL_SNIFFER]
    assert list(lat.valid[:, 0, 0]) == [False, True] and list(st.blocked[:, TOOL_SNIFFER, 0]) == [False, True]


def test_a_beam_another_tool_holds_broken_does_not_switch_for_this_one():
    """While the sniffer's tip holds beam M broken (set by hand in trial 1), a peg
    crossing the beams reads N and P alone: M's light is already cut, so it neither
    breaks nor remakes for the peg. Trial 0, with M clear, reads all three."""
    model, truth, st, ex = start(n=2, **NOISELESS)
    st.held[:] = HELD_PEG
    st.blocked[1, TOOL_SNIFFER, 0] = True
    x_c, y0, y1 = pass_zone(ex, TOOL_HELD)
    ex.move(GRIPPER, xy=np.tile([x_c, y0], (2, 1)))
    ex.move(GRIPPER, z=pass_z(ex, TOOL_HELD))
    vp = model.scenario.motion.pass_speed_mm_s
    lat = ex.move(GRIPPER, xy=np.tile([x_c, y1], (2, 1)), speed=vp).beams[TOOL_HELD]
    assert lat.valid[0].all()
    assert not lat.valid[1, 0].any() and lat.valid[1, 1:].all()
    assert st.blocked[1, TOOL_SNIFFER, 0] and not st.blocked[:, TOOL_HELD].any()  # the peg passed through


def pass_through_beams(n: int, seed: int):
    """A cell whose sniffer has just passed through the three beams along +y at the
    aperture's centre, at beam height: (model, truth, state, executor, the pass's readings)."""
    model, truth, st, ex = start(n=n, seed=seed)
    x = model.scenario.crossbeam.aperture_center_x_mm
    ex.move(SNIFFER, xy=np.tile([x, 600.0], (n, 1)))
    ex.move(SNIFFER, z=model.beam_z_mm - 2.0)
    return model, truth, st, ex, ex.move(SNIFFER, xy=np.tile([x, 700.0], (n, 1)), speed=100.0).beams[TOOL_SNIFFER]


def test_a_reading_read_later_is_the_reading_read_at_once():
    """Switch points are solved when a reading is first read (hits.Latched): read
    after two more moves (one a pass of its own), a pass's readings are the very
    numbers the same pass gave when read at once, and so is everything after it."""
    def session(read_at_once: bool):
        model, truth, st, ex, first = pass_through_beams(6, 9)
        x = model.scenario.crossbeam.aperture_center_x_mm
        early = [first.s.copy(), first.t_latch.copy(), first.r_latch.copy()] if read_at_once else []
        back = ex.move(SNIFFER, xy=np.tile([x + 2.0, 600.0], (6, 1)), speed=100.0).beams[TOOL_SNIFFER]
        ex.move(SNIFFER, z=80.0)
        assert first.valid.all() and back.valid.all()  # six switches each way
        return early or [first.s, first.t_latch, first.r_latch], [back.r_latch, st.r, st.beam_noise, st.clock]

    (early, after), (late, after_late) = session(True), session(False)
    for x, y in zip(early + after, late + after_late, strict=True):
        np.testing.assert_array_equal(x, y)


def test_one_beams_readings_alone_are_those_of_the_whole_solve(monkeypatch):
    """`Latched.of(g)` solves beam g's switches alone (a calibration crossing reads one
    beam): the numbers are those the whole solve gives that beam, other beams' switches
    are not refined, and the whole solve after it is unchanged."""
    import twin.sensors as sensors

    def crossing(read_one_first: bool):
        lat = pass_through_beams(n, 4)[4]
        assert lat.valid.all()  # all three beams crossed
        refined, real = [], sensors._refine_beam

        def counting(truth, module, offset, ch, n, s, target, mask):
            refined.append(mask.sum(axis=(0, 1, 3)))
            return real(truth, module, offset, ch, n, s, target, mask)
        monkeypatch.setattr(sensors, "_refine_beam", counting)
        one = [a.copy() for a in lat.of(1)] if read_one_first else None
        whole = [lat.s, lat.t, lat.t_latch, lat.r_latch]
        monkeypatch.setattr(sensors, "_refine_beam", real)
        return one, whole, refined

    n = 6  # trials, each breaking and making every beam once
    one, whole, refined = crossing(True)
    _, whole_alone, _ = crossing(False)
    assert [list(r) for r in refined] == [[0, 2 * n, 0], [2 * n] * 3]  # beam N alone, then all
    for x, y, z in zip(one, whole, whole_alone, strict=True):
        np.testing.assert_array_equal(x, y[:, 1])
        np.testing.assert_array_equal(y, z)


# ---- the spiral motion ------------------------------------------------------------------------------
def test_spiral_stops_on_the_first_hole_reading():
    model, truth, st, ex = start(**NOISELESS)
    verts = search_spiral(model)
    centre = sniffer_over(ex, truth, truth.holes[:, 1] + [4.0, -4.5])
    t0 = st.clock[:, SNIFFER].copy()
    reads, saw = spiral(ex, SNIFFER, centre, verts, "sniffing")
    assert reads.all() and saw.all() and (st.sniff == 1).all()
    d = np.linalg.norm(spot_at(truth, st.r[:, SNIFFER, :2]) - truth.holes[:, 1], axis=-1)
    brake = model.scenario.motion.search_speed_mm_s ** 2 / (2 * model.scenario.motion.xy_accel_mm_s2)
    assert (d < model.hole_r_eff_mm).all() and (d > model.hole_r_eff_mm - brake - 1e-6).all()  # just past the edge
    # it stopped where the spiral first reaches the hole: no earlier vertex is inside it
    path = spot_at(truth, centre[:, None] + verts[None])  # (B, N, 2)
    inside = np.linalg.norm(path - truth.holes[:, 1, None], axis=-1) < model.hole_r_eff_mm
    first_in = np.argmax(inside, axis=1)
    for i in range(4):  # it stops on the chord into the first vertex inside the hole
        np.testing.assert_allclose(st.r[i, SNIFFER, :2], centre[i] + verts[first_in[i]], atol=0.5)
        assert np.linalg.norm(st.r[i, SNIFFER, :2] - centre[i] - verts[first_in[i] - 1]) <= 0.6
    assert (st.clock[:, SNIFFER] - t0 > 2.0).all() and (ex.spent["sniffing"] > 2.0).all()


def test_spiral_leaves_trials_that_read_a_hole_or_are_not_active_where_they_are():
    model, truth, st, ex = start(**NOISELESS)
    verts = search_spiral(model)
    targets = truth.holes[:, 1] + np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 0.0], [0.0, 4.0]])
    centre = sniffer_over(ex, truth, targets)
    before = st.copy()
    reads, saw = spiral(ex, SNIFFER, centre, verts, "sniffing", active=np.array([True, True, False, True]))
    assert list(reads) == [True, True, False, True] and list(saw) == [False, True, False, True]
    np.testing.assert_array_equal(st.r[[0, 2], SNIFFER], before.r[[0, 2], SNIFFER])
    assert (np.linalg.norm(st.r[[1, 3], SNIFFER, :2] - centre[[1, 3]], axis=1) > 0.5).all()


# ---- bugs found and fixed -----------------------------------------------------------------------------------------
def test_move_until_when_every_trial_is_refused_reads_nothing():
    _, _, st, ex = start(per_trial=True, **NOISELESS)
    ex.refuse(np.ones(4, bool), "earlier")
    before = st.copy()
    found, _ = ex.move_until(SNIFFER, [1.0, 0.0], 20.0, 10.0, LEAVE, "sniffing")
    assert not found.any()
    np.testing.assert_array_equal(st.r, before.r)

