"""A prismatic peg's whole cycle (twin-physics section 8): the polygonal hole
sniffed, the peg's pose from its passes, the turn, dead-reckoning insertion, and
the outcome rule of a polygon inside a polygon. The claims are the twin's own
measurements against each other, not numbers written here."""

from __future__ import annotations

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
