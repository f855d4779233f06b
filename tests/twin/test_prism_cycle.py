"""A prismatic peg's whole cycle (twin-physics section 8): the polygonal hole
sniffed, the peg's pose from its passes, the turn, dead-reckoning insertion, and
the outcome rule of a polygon inside a polygon. The claims are the twin's own
measurements against each other, not numbers written here."""

from __future__ import annotations

import numpy as np
import pytest

from twin.campaign import run_row, wilson
from twin.cell import Cell
from twin.scenario import Scenario, apply_overrides, validate

TRIALS = 1200


def square(**over) -> Scenario:
    return validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), {"peg.shape": "polygon", **over}))


def row(**over) -> dict:
    return run_row(square(**over), None, 0, TRIALS, 5, None)


def test_turning_before_the_pass_beats_turning_after_it_because_of_the_grasp_offset():
    """At the default 0.3 mm grasp offset, turning the peg after its pass carries it
    round the gripper's axis unmeasured: its insertion error grows and success drops
    well below turning first and passing again. With no grasp offset the two are
    alike: the offset is the cause. Inserting at the nominal angle fails."""
    before, after, none = row(), row(**{"strategy.turn": "after_pass"}), row(**{"strategy.turn": "none"})
    ci = lambda r: wilson(r["successful"], r["attempted"])  # noqa: E731
    assert ci(before)[0] > ci(after)[1], (before["success_rate"], after["success_rate"])
    assert after["error_um"]["insertion"]["mean"] > 1.5 * before["error_um"]["insertion"]["mean"]
    assert ci(none)[1] < ci(after)[0]
    assert none["angle_error_mrad"]["insertion"]["mean"] > 10 * before["angle_error_mrad"]["insertion"]["mean"]
    centred = {"peg.grasp_offset_mm": 0.0}
    b0, a0 = row(**centred), row(**{**centred, "strategy.turn": "after_pass"})
    lo_b, hi_b = ci(b0)
    lo_a, hi_a = ci(a0)
    assert lo_a < hi_b and lo_b < hi_a, (b0["success_rate"], a0["success_rate"])  # alike within their noise
    assert a0["error_um"]["insertion"]["mean"] < 1.2 * b0["error_um"]["insertion"]["mean"]


def test_the_interactive_cell_inserts_a_square_peg_and_reports_its_angles():
    cell = Cell(square(), seed=4)
    cell.calibrate()
    rep = cell.insert(1)
    assert rep["outcome"]["attempted"] and "angle_error_mrad" in rep["outcome"]
    for name in ("hole_estimate", "peg_estimate"):
        assert abs(rep[name]["angle"]["error_mrad"]) < 5.0
    assert "diameter" not in rep["hole_estimate"]
    assert rep["outcome"]["inserted"] == (rep["outcome"]["overlap_um"] <= 0)


@pytest.mark.parametrize("over", [{"strategy.kind": "informed_plus"}, {"sniffer.mount": "gripper"}])
def test_what_prisms_do_not_support_is_said(over):
    from twin.errors import ScenarioError
    with pytest.raises(ScenarioError, match="polygon"):
        square(**over)


def test_a_missed_pick_is_reported_not_turned():
    """The pick misses (the bin is not where the guess says): the pass sees no peg and
    the cell says so, as for a round peg; it does not turn or pass again for nothing."""
    cell = Cell(square(), seed=4)
    cell.calibrate()
    cell.truth.bin_pick[:] += 8.0
    rep = cell.insert(1)
    assert rep["outcome"]["declined"] == "no peg in the pass (pick missed)"


def test_a_refused_trial_leaves_the_rest_of_its_batch_running():
    """A trial refused before its hole is sniffed stands still (its wall points all one
    point): the others are sniffed, turned and inserted as if it were not there."""
    from twin.calibration import calibrate
    from twin.cycle import insertion_cycle, setup
    from twin.executor import Executor
    from twin.model import compile_model
    from twin.state import initial_state
    from twin.strategy import run
    from twin.truth import draw
    model = compile_model(square())
    rng = np.random.default_rng(3)
    truth = draw(model, rng, 8)
    st = initial_state(model, truth, rng)
    ex = Executor(model, truth, st, rng, per_trial=True)
    run(calibrate(ex))
    setup(ex)
    ex.refuse(np.arange(8) == 0, "test: refused")
    res = insertion_cycle(ex, np.ones(8, dtype=int))
    assert not res["outcome"]["inserted"][0] and res["outcome"]["inserted"][1:].mean() > 0.5


def test_a_shape_whose_axis_is_off_its_chords_midpoint_is_sniffed_again():
    """A right triangle around its axis: Fig. 6's chords' midpoint is far from the axis,
    so some first probes meet another wall than the one aimed at; the fit's residual
    shows it, those trials probe again from the fitted pose, and the hole comes out as
    well as a square's."""
    tri = row(**{"peg.vertices_mm": [[-2.0, -2.0], [6.0, -2.0], [-2.0, 6.0]], "peg.grasp_rotation_deg": 3.0})
    sq = row()
    assert tri["error_um"]["hole"]["p95"] < 2.0 * sq["error_um"]["hole"]["p95"], (tri["error_um"], sq["error_um"])
    assert tri["sensing_failed"] < 0.02 * TRIALS


def test_after_the_pass_the_peg_s_angle_is_the_turned_one():
    """With the turn after the pass, the angle the controller holds is the first pass's
    plus its commanded turn: its error stays that pass's, not the turn's."""
    after = row(**{"strategy.turn": "after_pass"})
    assert after["angle_error_mrad"]["peg"]["mean"] < 2.0
