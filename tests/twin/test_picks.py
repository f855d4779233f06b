"""Rough guesses, picks without hidden truth, and campaigns that go on when some
trials are refused (twin-physics section 1: parts bin, initial guesses)."""

from __future__ import annotations

import numpy as np
import pytest

from twin.campaign import run_row, trial_batch
from twin.cell import Cell
from twin.errors import StrategyError, TwinError
from twin.scenario import Scenario, apply_overrides, validate


def scenario(**over) -> Scenario:
    return validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), over))


def test_rough_hole_guesses_land_in_the_hole_and_the_spiral_rarely_runs():
    """+-2 mm per axis is at most 2.8 mm off a 6.4 mm hole: the guess lands inside,
    so no trial spends time on the spiral; a nominal guess searches in every trial."""
    rough = trial_batch(scenario(), np.random.default_rng(1), 300)
    blind = trial_batch(scenario(**{"fixture.guess": "nominal"}), np.random.default_rng(1), 300)
    assert not rough["searched"].any() and rough["t_sniffing"].max() < 4.0
    # the drawing's position lands in the hole only when the fixture moved less than
    # a hole radius (pi 3.2^2 / 20^2 = 8%): the spiral runs in the rest
    assert 0.85 < blind["searched"].mean() < 0.98
    assert np.mean(blind["t_sniffing"]) > 2 * np.mean(rough["t_sniffing"])


def test_a_pick_goes_to_the_guess_and_captures_within_the_radius():
    exact = trial_batch(scenario(**{"bin.guess_error_mm": 0.0}), np.random.default_rng(2), 200)
    assert not exact["pick_missed"].any() and not exact["sensing_failed"].any()
    far = trial_batch(scenario(**{"bin.guess_error_mm": 6.0}), np.random.default_rng(2), 200)
    # uniform +-6 mm per axis: inside a 3 mm radius with probability pi 9 / 144 = 0.2
    assert 0.6 < far["pick_missed"].mean() < 0.95
    # every missed pick is seen in the pass, counted with its reason, and not inserted
    missed = far["pick_missed"]
    assert (far["declined"][missed] == "no peg in the pass (pick missed)").all()
    assert not far["inserted"][missed].any() and np.isnan(far["insertion"][missed]).all()
    assert far["inserted"][~missed].mean() > 0.9


def test_capture_radius_is_a_parameter():
    tight = trial_batch(scenario(**{"bin.capture_radius_mm": 0.5}), np.random.default_rng(3), 200)
    assert tight["pick_missed"].mean() > 0.8


def test_interactive_pick_before_calibration_aims_by_the_drawing():
    """Before the gripper knows C it has only the drawing's pick point: the bin is
    displaced up to 10 mm, so the pick usually misses, and the cell says so."""
    events = []
    misses = 0
    for seed in range(6):
        cell = Cell(scenario(), seed=seed, sink=events.append)
        rep = cell.pick()
        misses += rep["holding_true"] == "none"
        assert rep["holding"] == "peg"  # the controller believes it holds one
    picks = [e for e in events if e["type"] == "pick"]
    assert all(p["aimed"] == "drawing" for p in picks) and misses >= 3


def test_interactive_missed_pick_is_found_by_the_pass():
    sc = scenario(**{"bin.capture_radius_mm": 0.01})
    cell = Cell(sc, seed=5)
    cell.calibrate()
    assert cell.pick()["holding_true"] == "none"
    with pytest.raises(StrategyError, match="saw no peg"):
        cell.localize_peg()
    assert cell.snapshot()["parts"]["holding"] == "none"  # the controller learned it
    cell = Cell(sc, seed=5)
    cell.calibrate()
    rep = cell.insert(1)
    assert rep["outcome"] == {**rep["outcome"], "inserted": False, "attempted": False,
                              "declined": "no peg in the pass (pick missed)"}
    assert not cell.snapshot()["holes"][1]["filled"]


@pytest.mark.parametrize("angles", [(30.0, -50.0), (35.0, -45.0), (70.0, -70.0)])
def test_any_beam_layout_calibrates_and_runs(angles):
    """The calibration's crossings are re-centred on the cross-beam the coarse pass
    found, so a layout the schema accepts never hits the beam heads."""
    sc = scenario(**{"crossbeam.n.angle_deg": angles[0], "crossbeam.p.angle_deg": angles[1],
                     "calibration.span_mm": 20.0})
    out = trial_batch(sc, np.random.default_rng(4), 400)
    assert (out["refused"] == "").all(), set(out["refused"])
    assert out["inserted"].mean() > 0.9


def test_a_campaign_goes_on_when_some_trials_are_refused():
    """Staged 500 mm before the hole, a peg for a hole off the aperture's x would
    cross the beam heads low: those trials are refused, counted by reason, and
    fail; the rest run as before."""
    sc = scenario(**{"strategy.stage_before_hole_mm": 500.0})
    row = run_row(sc, None, 0, 300, 7)
    assert row["refused"] == {"cross-beam heads": 200}  # holes 0 and 2 of every three
    assert 90 <= row["successful"] <= 100
    assert row["cycle_s"]["total"] > 0


def test_a_scenario_that_refuses_every_trial_is_an_error():
    sc = scenario(**{"strategy.stage_before_hole_mm": 500.0, "fixture.holes_mm": [[370.0, 1050.0]]})
    with pytest.raises(TwinError, match="every trial was refused.*cross-beam heads: 30"):
        run_row(sc, None, 0, 30, 7)


def test_span_beyond_the_aperture_is_a_clear_error():
    with pytest.raises(Exception, match="span_mm = 40.0 exceeds the aperture"):
        scenario(**{"calibration.span_mm": 40.0})
