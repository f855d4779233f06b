"""The strategy's own decisions (twin.strategy) and the cycle's sequencing
(twin.cycle): where the calibration's crossings and a pass go, where the gripper
aims, what an insertion does with trials that may not attempt, why a trial is
declined, and how two modules' operations interleave on the simulated clock.
Units: mm, s."""

from __future__ import annotations

import numpy as np
import pytest

from twin.calibration import APERTURE_MARGIN_MM, CROSSING_HALF_MM, crossing_spans
from twin.cycle import WAIT, schedule, sensing_failures
from twin.errors import InterlockError, StrategyError
from twin.executor import Executor
from twin.localize import BeamCalibration
from twin.model import GRIPPER, SNIFFER, compile_model
from twin.scenario import Scenario, apply_overrides, validate
from twin.state import HELD_NONE, HELD_PEG, TOOL_HELD, TOOL_SNIFFER, initial_state, tools_on
from twin.strategy import (
    gripper_at_c,
    insert,
    latency_shift,
    pass_zone,
    pick_point,
    run,
    sniff_hole,
)
from twin.truth import draw, reported_for_true

NOISELESS = {
    "crossbeam.edge_noise_um": 0.0, "sniffer.edge_noise_um": 0.0, "modules.repeatability_um": 0.0,
    "modules.pass_jitter_um": 0.0, "crossbeam.latency_min_us": 0.0, "crossbeam.latency_max_us": 0.0,
    "crossbeam.hysteresis_um": 0.0, "sniffer.hysteresis_um": 0.0,
}


def start(n: int = 4, seed: int = 1, **over):
    model = compile_model(validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), over)))
    rng = np.random.default_rng(seed)
    truth = draw(model, rng, n)
    st = initial_state(model, truth, rng)
    return model, truth, st, Executor(model, truth, st, rng)


def synthetic_calibration(n: int, module: int, crossing=(410.0, 670.0)) -> BeamCalibration:
    """Three lines at the nominal angles, N and P through `crossing`."""
    ang = np.radians(np.tile([0.0, 40.0, -35.0], (n, 1)))
    pt = np.tile([[400.0, 650.0], list(crossing), list(crossing)], (n, 1, 1))
    return BeamCalibration(ang, pt, np.zeros((n, 3)), module=module)


# ---- where the strategy goes ----------------------------------------------------------------------
@pytest.mark.parametrize("n_deg,span,expect_n", [(40.0, 10.0, 10.0), (40.0, 20.0, 2 * (13.5 - 6 * np.sin(
    np.radians(40.0)))), (70.0, 20.0, 2 * (13.5 - 6 * np.sin(np.radians(70.0))))])
def test_crossing_spans_cut_the_span_for_steep_beams(n_deg, span, expect_n):
    _, _, _, ex = start(1, **{"crossbeam.n.angle_deg": n_deg, "calibration.span_mm": span})
    m, n, p = crossing_spans(ex)
    assert m == span and p == span  # M is flat; P at -35 deg leaves room for 20 mm
    assert n == pytest.approx(expect_n, abs=1e-12)
    # every perpendicular crossing then stays inside the aperture, less its margin
    half = ex.sc.crossbeam.aperture_half_width_mm - APERTURE_MARGIN_MM
    for s, th in zip((m, n, p), ex.model.beam_angle_nom_rad):
        assert s / 2 + CROSSING_HALF_MM * abs(np.sin(th)) <= half + 1e-12


def test_crossing_spans_that_cannot_fit_are_a_clear_error():
    _, _, _, ex = start(1, **{"crossbeam.aperture_half_width_mm": 5.0, "calibration.span_mm": 5.0})
    with pytest.raises(StrategyError, match=r"beam N at 40\.0 deg does not fit the 10\.0 mm aperture"):
        crossing_spans(ex)


@pytest.mark.parametrize("mount", ["module", "gripper"])
def test_a_pass_zone_starts_before_m_and_ends_when_every_tool_is_clear(mount):
    model, _, _, ex = start(1, **{"sniffer.mount": mount})
    cb, sg = ex.sc.crossbeam, ex.sc.strategy
    offsets = {TOOL_HELD: np.zeros(2), TOOL_SNIFFER: np.asarray(ex.sc.sniffer.gripper_offset_mm)
               if mount == "gripper" else np.zeros(2)}
    for tool in (TOOL_HELD, TOOL_SNIFFER):
        x, y0, y1 = pass_zone(ex, tool)
        off = offsets[tool]
        assert x + off[0] == cb.aperture_center_x_mm  # the tool, not the module, goes through the aperture
        assert y0 + off[1] == cb.m.through_mm[1] - sg.pass_approach_mm
        module = GRIPPER if tool == TOOL_HELD else model.sniffer_module
        assert min(y1 + offsets[t][1] for t in tools_on(model, module)) == cb.keepout_y_mm[1]


def test_latency_shift_only_when_compensating():
    _, _, _, ex = start(1)
    assert latency_shift(ex, 100.0) == 0.0
    _, _, _, ex = start(1, **{"strategy.latency_compensation": True})
    assert latency_shift(ex, 100.0) == pytest.approx(100.0 * 35e-6, rel=1e-12)  # mean of 20..50 us


def test_pick_point_from_the_drawing_until_the_gripper_knows_c():
    model, _, st, ex = start(3)
    assert gripper_at_c(ex) is None
    target, how = pick_point(ex)
    assert how == "drawing"
    np.testing.assert_array_equal(target, np.tile(model.bin_pick_nom_mm, (3, 1)))
    st.estimates["calibration"] = synthetic_calibration(3, SNIFFER)  # the sniffer's frame says nothing of the gripper
    assert pick_point(ex)[1] == "drawing"
    st.estimates["peg"] = {"x": np.full(3, 401.0), "y": np.full(3, 660.0)}
    target, how = pick_point(ex)
    assert how == "cross-beam"
    np.testing.assert_allclose(target, np.array([401.0, 660.0]) + st.guess_pick_c, atol=1e-12)
    st.estimates["calibration"] = synthetic_calibration(3, GRIPPER)  # the pin's crossings come first
    np.testing.assert_allclose(gripper_at_c(ex), np.tile([410.0, 670.0], (3, 1)), atol=1e-9)
    np.testing.assert_allclose(pick_point(ex)[0], [410.0, 670.0] + st.guess_pick_c, atol=1e-9)


def test_fig3_gripper_knows_c_from_the_sniffer_tip_and_its_nominal_offset():
    _, _, st, ex = start(2, **{"sniffer.mount": "gripper"})
    st.estimates["sniffer"] = {"x": np.array([400.0, 402.0]), "y": np.array([700.0, 701.0]), "ok": np.ones(2, bool)}
    np.testing.assert_allclose(gripper_at_c(ex), [[400.0, 660.0], [402.0, 661.0]], atol=1e-12)


def test_sniff_hole_aims_at_the_guess_from_c_or_from_the_drawing():
    """The first move of Algorithm 2 goes to the guess: relative to the sniffer's C
    when its localization is good, else from the drawing's C."""
    model, _, st, ex = start(2)
    hole = np.array([0, 2])
    op = sniff_hole(ex, hole)
    next(op)
    drawing = model.crossing_nom_mm + st.guess_holes_c[[0, 1], hole]
    np.testing.assert_allclose(st.r[:, SNIFFER, :2], drawing, atol=1e-12)
    _, _, st, ex = start(2)
    st.estimates["sniffer"] = {"x": np.array([395.0, 396.0]), "y": np.array([665.0, 666.0]),
                               "ok": np.array([True, False])}
    next(sniff_hole(ex, hole))
    np.testing.assert_allclose(st.r[0, SNIFFER, :2], [395.0, 665.0] + st.guess_holes_c[0, 0], atol=1e-12)
    np.testing.assert_allclose(st.r[1, SNIFFER, :2], model.crossing_nom_mm + st.guess_holes_c[1, 2], atol=1e-12)


# ---- insertion ------------------------------------------------------------------------------------
def holding(n: int = 4):
    """A noiseless cell whose gripper holds a peg on its axis; the exact target of each hole."""
    model, truth, st, ex = start(n, **NOISELESS)
    st.held[:] = HELD_PEG
    st.gripped[:] = HELD_PEG
    hole = np.arange(n) % model.n_holes
    target = reported_for_true(truth, GRIPPER, truth.holes[np.arange(n), hole], st.grasp)
    return model, st, ex, hole, target


def test_insert_leaves_trials_that_do_not_attempt_where_they_are():
    model, st, ex, hole, target = holding()
    attempt = np.array([True, False, True, False])
    before = st.copy()
    out = run(insert(ex, hole, target, attempt=attempt))
    assert list(out["attempted"]) == list(attempt) and list(out["inserted"]) == list(attempt)
    np.testing.assert_array_equal(st.filled[np.arange(4), hole], attempt)
    assert st.filled.sum() == 2
    np.testing.assert_array_equal(st.r[~attempt, GRIPPER, :2], before.r[~attempt, GRIPPER, :2])
    np.testing.assert_allclose(st.r[attempt, GRIPPER, :2], target[attempt], atol=1e-12)
    assert list(st.held) == [HELD_NONE, HELD_PEG, HELD_NONE, HELD_PEG]  # released only in its hole
    assert (out["radial_error"][attempt] < 1e-6).all()


def test_insert_descends_into_the_hole_or_stops_on_the_plate():
    model, st, ex, hole, target = holding()
    miss = target + np.array([[0.0, 0.0], [0.0, 0.02], [0.0, 0.0], [1.0, 0.0]])  # 20 um, 1 mm off
    attempt = np.array([True, True, True, False])
    op = insert(ex, hole, miss, attempt=attempt)
    for _ in range(3):  # over the hole, down to 1 mm above the plate, the descent
        next(op)
    top, depth = ex.sc.fixture.plate_top_mm, ex.sc.insertion.depth_mm
    np.testing.assert_allclose(st.r[:, GRIPPER, 2], [top - depth, top, top - depth, 80.0], atol=1e-12)
    out = run(op)
    assert list(out["inserted"]) == [True, False, True, False]
    assert out["radial_error"][1] == pytest.approx(0.02, rel=1e-2)
    assert st.held[1] == HELD_PEG and not st.filled[1].any()  # the peg stays in the fingers


def test_insert_refuses_only_for_trials_that_attempt():
    model, st, ex, hole, target = holding()
    st.held[1] = st.gripped[1] = HELD_NONE
    st.filled[3, hole[3]] = True
    with pytest.raises(InterlockError, match="holds no peg"):
        run(insert(ex, hole, target))
    model, st, ex, hole, target = holding()
    st.filled[3, hole[3]] = True
    with pytest.raises(InterlockError, match="is already filled"):
        run(insert(ex, hole, target))
    st.held[1] = st.gripped[1] = HELD_NONE
    out = run(insert(ex, hole, target, attempt=np.array([True, False, True, False])))
    assert list(out["inserted"]) == [True, False, True, False]


# ---- the cycle's decisions and its scheduling ---------------------------------------------------------
def test_sensing_failures_name_the_earliest_step_that_failed():
    t, f = True, False
    c_s = {"ok": np.array([t, t, t, t, f])}
    hole = {"ok": np.array([t, t, t, f, f])}
    peg = {"ok": np.array([t, f, f, f, f]), "seen": np.array([t, t, f, t, f])}
    assert list(sensing_failures(c_s, hole, peg)) == [
        "", "peg pass incomplete", "no peg in the pass (pick missed)", "hole sniffing failed",
        "sniffer localization failed"]


def dwells(ex, module: int, steps: list, log: list):
    """An operation of `module`: dwell each dt (or yield WAIT), logging its start."""
    for dt in steps:
        if dt is WAIT:
            yield WAIT
            continue
        log.append((module, round(float(ex.st.clock[0, module]), 9)))
        ex.dwell(module, dt, "work", "step")
        yield


def test_schedule_advances_the_module_earliest_on_the_clock():
    _, _, st, ex = start(1)
    log: list = []
    schedule(ex, {GRIPPER: dwells(ex, GRIPPER, [1.0] * 3, log), SNIFFER: dwells(ex, SNIFFER, [0.4] * 5, log)})
    g, s = GRIPPER, SNIFFER
    assert log == [(g, 0.0), (s, 0.0), (s, 0.4), (s, 0.8), (g, 1.0), (s, 1.2), (s, 1.6), (g, 2.0)]
    np.testing.assert_allclose(st.clock[0], [3.0, 2.0])
    assert not ex.spent["wait"].any()


def test_a_wait_resumes_when_the_other_is_done_at_its_clock():
    _, _, st, ex = start(1)
    log: list = []
    schedule(ex, {GRIPPER: dwells(ex, GRIPPER, [1.0, WAIT, 0.5], log), SNIFFER: dwells(ex, SNIFFER, [0.4] * 5, log)})
    assert log[-1] == (GRIPPER, 2.0) and [m for m, _ in log[:-1]].count(SNIFFER) == 5
    np.testing.assert_allclose(ex.spent["wait"], [1.0])  # 1.0 s idle until the sniffer's 2.0 s
    np.testing.assert_allclose(st.clock[0], [2.5, 2.0])
    # the other way round: the waiting module is already later, so nothing is booked
    _, _, st, ex = start(1)
    schedule(ex, {GRIPPER: dwells(ex, GRIPPER, [3.0, WAIT, 0.5], []), SNIFFER: dwells(ex, SNIFFER, [0.4], [])})
    np.testing.assert_allclose(ex.spent["wait"], [0.0])
    np.testing.assert_allclose(st.clock[0], [3.5, 0.4])


def test_the_filled_hole_refusal_names_the_filled_hole():
    model, st, ex, hole, target = holding(3)
    st.filled[1, hole[1]] = True  # trial 1's hole 1; trial 0 aims at hole 0, which is empty
    with pytest.raises(InterlockError, match="hole 1 is already filled"):
        run(insert(ex, hole, target))
