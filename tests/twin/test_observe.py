"""twin.observe: the one fold of the stream agrees with the cell it came from."""

from __future__ import annotations

import pytest

from twin.cell import Cell
from twin.events import from_dict, to_dict
from twin.model import MODULES
from twin.observe import Look
from twin.scenario import Scenario


def _agrees(cell: Cell, look: Look) -> None:
    snap = cell.snapshot()
    assert look.beams() == {b: v["broken"] for b, v in snap["beams"].items()}
    sm = MODULES[cell.model.sniffer_module]
    assert look.sniffer_reading(cell.model, snap["modules"][sm]["reported_mm"]["z"]) == snap["sniffer_reading"]
    assert look.holding == snap["parts"]["holding_true"] and look.believed == snap["parts"]["holding"]
    assert look.grasp_mm == pytest.approx([snap["parts"]["grasp_true_mm"][k] for k in ("x_mm", "y_mm")], abs=1e-6)
    assert look.pegs_left == snap["parts"]["pegs_left"]
    assert look.filled == {h["hole"] for h in snap["holes"] if h["filled"]}


@pytest.mark.parametrize("mount", ["module", "gripper"])
def test_the_fold_of_a_session_is_the_cell(mount):
    """After every command, the events folded in time order show what the cell's
    own snapshot says: beams, the sniffer's reading (out of range included),
    what the gripper truly holds and believes, its grasp offset, pegs, filled holes."""
    events: list[dict] = []
    sc = Scenario.model_validate({"sniffer": {"mount": mount}})
    cell = Cell(sc, seed=3, sink=events.append)
    look = Look.from_snapshot(cell.snapshot())
    done = 0

    def step():
        nonlocal done
        for ev in sorted(events[done:], key=lambda e: e["t_s"]):
            look.apply(ev)
        done = len(events)
        _agrees(cell, look)

    for command in (cell.calibrate, cell.localize_sniffer, lambda: cell.localize_hole(0), cell.localize_peg,
                    cell.put_back, lambda: cell.insert(1), cell.pick):
        command()
        step()
    if mount == "module":
        cell.jog("sniffer", target_mm=[None, None, 12.0])  # the spot at its standoff over the plate
        step()
        assert look.sniffer_reading(cell.model, 12.0) in ("hole", "surface")


def test_every_event_round_trips_through_its_type():
    events: list[dict] = []
    cell = Cell(Scenario(), seed=5, sink=events.append)
    cell.calibrate()
    cell.insert(0)
    kinds = {e["type"] for e in events}
    assert {"reset", "motion", "switch", "dwell", "grasp", "pick", "insertion", "estimate", "insertion_result",
            "calibration", "wait"} <= kinds
    for e in events:
        typed = from_dict(e)
        assert typed is not None and to_dict(typed) == e, e["type"]
