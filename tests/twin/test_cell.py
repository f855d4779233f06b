"""The interactive cell: a batch of one on the shared executor."""

from __future__ import annotations

import numpy as np
import pytest

from twin.cell import Cell
from twin.errors import InterlockError, StrategyError, UnknownName
from twin.motion import position_at_event
from twin.scenario import Scenario, apply_overrides, validate

QUIET = {  # every random and systematic error term off
    "crossbeam.edge_noise_um": 0.0, "sniffer.edge_noise_um": 0.0, "modules.repeatability_um": 0.0,
    "modules.pass_jitter_um": 0.0, "crossbeam.latency_min_us": 0.0, "crossbeam.latency_max_us": 0.0,
    "crossbeam.hysteresis_um": 0.0, "sniffer.hysteresis_um": 0.0, "modules.tooth_amplitude_um": 0.0,
    "platen.field_amplitude_um": 0.0, "platen.scale_ppm": 0.0, "modules.scale_ppm": 0.0,
}


def scenario(**over) -> Scenario:
    return validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), over))


def test_insertion_reports_estimates_beside_truth():
    events = []
    cell = Cell(scenario(), seed=11, sink=events.append)
    cell.calibrate()
    rep = cell.insert(1)
    assert rep["outcome"]["margin_um"] == pytest.approx(12.5)
    for key in ("sniffer_estimate", "hole_estimate", "peg_estimate", "target"):
        r = rep[key]
        for ax in ("x", "y"):
            err = (r["estimate"][f"{ax}_mm"] - r["truth"][f"{ax}_mm"]) * 1e3
            assert r["error_um"][ax] == pytest.approx(err, abs=2e-3)
    assert rep["outcome"]["radial_error_um"] < 30
    assert sum(rep["cycle_s"][k] for k in ("transport", "localization", "wait")) == pytest.approx(
        rep["cycle_s"]["total"])
    types = {e["type"] for e in events}
    assert {"motion", "switch", "estimate", "insertion", "insertion_result"} <= types
    assert cell.snapshot()["holes"][1]["filled"] == rep["outcome"]["inserted"]


def test_noiseless_cell_inserts_on_the_truth():
    cell = Cell(scenario(**QUIET), seed=5)
    cell.calibrate()
    for hole in range(3):
        rep = cell.insert(hole)
        assert rep["outcome"]["inserted"], rep["outcome"]
        assert rep["outcome"]["radial_error_um"] < 0.05
        assert rep["hole_estimate"]["error_um"]["radial"] < 0.05


def test_refusals_move_nothing():
    cell = Cell(scenario(), seed=3)
    before = cell.snapshot()
    with pytest.raises(InterlockError, match="platen"):
        cell.jog("gripper", target_mm=[5.0, None, None])
    with pytest.raises(InterlockError, match="cross-beam heads"):  # an empty gripper's fingers at z 20
        cell.jog("gripper", target_mm=[350.0, 650.0, 5.0])
    with pytest.raises(InterlockError, match="within"):  # footprints: the sniffer into the gripper
        cell.jog("sniffer", target_mm=[400.0, 300.0, None])
    with pytest.raises(InterlockError, match="not calibrated"):
        cell.insert(0)
    with pytest.raises(UnknownName, match="valid: gripper, sniffer"):
        cell.jog("camera", delta_mm=[1, 0, 0])
    with pytest.raises(UnknownName):
        cell.localize_hole(7)
    after = cell.snapshot()
    assert after["modules"] == before["modules"] and after["t_s"] == before["t_s"]


def test_filled_hole_is_refused():
    cell = Cell(scenario(**QUIET), seed=2)
    cell.calibrate()
    assert cell.insert(0)["outcome"]["inserted"]
    with pytest.raises(InterlockError, match="already filled"):
        cell.insert(0)


def test_jog_through_beam_breaks_and_makes_it():
    events = []
    cell = Cell(scenario(**QUIET), seed=4, sink=events.append)
    cell.calibrate()  # the gripper then knows the cross-beam frame, and so the pick point's guess
    assert cell.pick()["holding_true"] == "peg"
    cell.jog("gripper", target_mm=[400.0, 600.0, None])
    cell.jog("gripper", target_mm=[None, None, 20.0])  # peg tip 10 mm below the beams
    events.clear()
    cell.jog("gripper", delta_mm=[0.0, 100.0, 0.0], speed_mm_s=50.0)
    sw = [(e["beam"], e["state"]) for e in events if e["type"] == "switch"]
    for beam in ("M", "N", "P"):
        assert sw.count((beam, "broken")) == 1 and sw.count((beam, "made")) == 1
    t = [e["t_s"] for e in events if e["type"] == "switch"]
    assert t == sorted(t)


def test_motion_events_replay_the_pose():
    events = []
    cell = Cell(scenario(), seed=8, sink=events.append)
    cell.jog("sniffer", delta_mm=[-30.0, -200.0, -20.0])
    motions = [e for e in events if e["type"] == "motion"]
    assert len(motions) == 2  # down last: xy first, then z
    last = motions[-1]
    end = position_at_event(last, last["t_s"] + last["duration_s"] + 1.0)
    rep = cell.snapshot()["modules"]["sniffer"]["reported_mm"]
    assert np.allclose(end, [rep["x"], rep["y"], rep["z"]])


def test_same_seed_same_events():
    def session(seed):
        ev = []
        c = Cell(scenario(), seed=seed, sink=ev.append)
        c.calibrate()
        c.insert(2)
        return ev
    assert session(9) == session(9)
    assert session(9) != session(10)


def test_spiral_gives_up_beyond_its_radius():
    cell = Cell(scenario(**{"fixture.displacement_mm": 0.0}), seed=1)
    cell.calibrate()
    cell.localize_sniffer()
    with pytest.raises(StrategyError, match="found no hole"):
        cell.localize_hole(1, guess_mm=[400.0, 1020.0])  # 30 mm off: beyond the 15 mm spiral
