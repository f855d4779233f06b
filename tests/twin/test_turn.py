"""The gripper's theta axis (twin.turn): a held part turns with the fingers about
the gripper's axis, so a part held off that axis moves by the offset times the
angle; the true turn carries the axis's scale and repeatability; a turn that
would sweep the part through the cross-beam is refused. Units: mm, rad."""

from __future__ import annotations

import numpy as np
import pytest

from twin.errors import InterlockError
from twin.executor import Executor
from twin.model import GRIPPER, compile_model
from twin.scenario import Scenario, apply_overrides, validate
from twin.state import HELD_PEG, initial_state, part_angle
from twin.truth import draw
from twin.turn import turn


def start(n=4, per_trial=False, **over):
    over = {"peg.shape": "polygon", **over}
    model = compile_model(validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), over)))
    rng = np.random.default_rng(8)
    truth = draw(model, rng, n)
    st = initial_state(model, truth, rng)
    st.held[:], st.gripped[:] = HELD_PEG, HELD_PEG
    st.grasp = np.tile([0.3, 0.0], (n, 1))
    return model, truth, st, Executor(model, truth, st, rng, per_trial=per_trial)


def test_the_part_is_carried_round_the_gripper_axis():
    model, truth, st, ex = start(**{"modules.theta_repeatability_mrad": 0.0})
    before = part_angle(truth, st).copy()
    t0 = st.clock[:, GRIPPER].copy()
    turn(ex, 0.1, "transport")
    true_turn = 0.1 * (1 + truth.theta_scale)
    np.testing.assert_allclose(part_angle(truth, st) - before, true_turn, atol=1e-15)
    np.testing.assert_allclose(st.grasp, 0.3 * np.stack([np.cos(true_turn), np.sin(true_turn)], -1), atol=1e-15)
    shift = np.linalg.norm(st.grasp - [0.3, 0.0], axis=1)
    assert np.all(shift > 0.029)  # 0.3 mm x 0.1 rad: 30 um, more than the clearance
    assert np.all(np.abs(truth.theta_scale) <= 100e-6) and np.any(truth.theta_scale != 0)
    mo = model.scenario.modules
    v, a = np.radians(mo.theta_speed_deg_s), np.radians(mo.theta_accel_deg_s2)
    t_move = 2 * np.sqrt(0.1 / a) if 0.1 < v * v / a else 0.1 / v + v / a  # a triangle or a trapezoid
    np.testing.assert_allclose(st.clock[:, GRIPPER] - t0, t_move + model.scenario.motion.settle_s, rtol=1e-9)
    turn(ex, 0.1, "transport")  # already there: nothing moves, no time passes
    np.testing.assert_allclose(st.clock[:, GRIPPER] - t0, t_move + model.scenario.motion.settle_s, rtol=1e-9)


def test_each_stop_draws_the_axis_repeatability():
    model, truth, st, ex = start(n=4000, **{"modules.theta_scale_ppm": 0.0})
    turn(ex, 0.05, "transport")
    err = st.theta[:, 1] - 0.05
    assert abs(np.std(err) / 1e-4 - 1) < 0.05 and abs(np.mean(err)) < 1e-5


def test_a_turn_inside_the_cross_beam_is_refused():
    model, truth, st, ex = start(n=2)
    x = model.scenario.crossbeam.aperture_center_x_mm
    ex.move(GRIPPER, xy=np.tile([x, 600.0], (2, 1)))
    ex.move(GRIPPER, z=28.0)  # pass height: the part's tip below the beams
    ex.move(GRIPPER, xy=np.tile([x, 640.0], (2, 1)))
    before = st.copy()
    with pytest.raises(InterlockError, match="cross-beam"):
        turn(ex, 0.1, "transport")
    np.testing.assert_array_equal(st.theta, before.theta)
    np.testing.assert_array_equal(st.grasp, before.grasp)
    ex.move(GRIPPER, xy=np.tile([x, 740.0], (2, 1)))  # beyond the cross-beam: free to turn
    turn(ex, 0.1, "transport")
    assert np.all(st.theta[:, 0] == 0.1)
