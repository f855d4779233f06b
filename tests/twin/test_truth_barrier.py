"""The truth barrier: nothing under the strategy (twin.strategy, twin.calibration,
twin.search, twin.localize, twin.cycle) reads the hidden truth, except through the sensor
physics, the gripper's and the outcome's rules, which the executor and the
physics modules run on its behalf.

The hidden truth (every field of CellTruth) and the hidden parts of the state
(true positions, repeatability, the grasp offset, what the gripper truly holds,
the sensors' pending level noise, the oracle's bookkeeping) are wrapped in
subclasses that record each read together with the module of the code that
made it. A campaign and an interactive session then run whole; a read made by
a strategy module fails the test, naming the field and the line.
"""

from __future__ import annotations

import ast
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

import twin.campaign
import twin.cell
from twin.scenario import Scenario, apply_overrides, validate
from twin.state import CellState
from twin.truth import CellTruth

STRATEGY = {"twin.strategy", "twin.calibration", "twin.search", "twin.localize", "twin.cycle"}
HIDDEN_STATE = {"p_true", "eps", "grasp", "held", "hidden", "beam_noise", "sniff_noise"}
READS: list[tuple[str, str, int]] = []


def _record(name: str) -> None:
    frame = sys._getframe(2)
    mod = frame.f_globals.get("__name__", "")
    if mod in STRATEGY:
        READS.append((mod, name, frame.f_lineno))


@dataclasses.dataclass(frozen=True)
class WatchedTruth(CellTruth):
    def __getattribute__(self, name):
        if not name.startswith("__") and name in CellTruth.__dataclass_fields__:
            _record(name)
        return object.__getattribute__(self, name)


@dataclasses.dataclass
class WatchedState(CellState):
    def __getattribute__(self, name):
        if name in HIDDEN_STATE:
            _record(name)
        return object.__getattribute__(self, name)


def _watched(obj, cls):
    return cls(**{f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)})


@pytest.fixture
def watched(monkeypatch):
    """Every truth and state the campaign and the cell make is a watched one."""
    for mod in (twin.campaign, twin.cell):
        draw, initial = mod.draw, mod.initial_state
        monkeypatch.setattr(mod, "draw", lambda *a, _d=draw, **k: _watched(_d(*a, **k), WatchedTruth))
        monkeypatch.setattr(mod, "initial_state", lambda *a, _i=initial, **k: _watched(_i(*a, **k), WatchedState))
    READS.clear()
    yield READS
    READS.clear()


def scenario(**over) -> Scenario:
    return validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), over))


def test_the_guard_sees_a_read(watched):
    """The test itself: a read from a strategy module is recorded."""
    truth = twin.campaign.draw(twin.campaign.compile_model(scenario()), np.random.default_rng(0), 2)
    assert isinstance(truth, WatchedTruth)
    code = compile("truth.holes", "<strategy>", "eval")
    eval(code, {"__name__": "twin.strategy", "truth": truth})
    assert watched == [("twin.strategy", "holes", 1)]


@pytest.mark.parametrize("over", [
    {},
    {"fixture.guess": "nominal", "strategy.hole_pattern": "two_diameters"},
    {"sniffer.mount": "gripper", "strategy.cylinder_fit": "lsq"},
    {"bin.guess_error_mm": 6.0, "faults.peg_slip_um": 10.0, "faults.beam_bump_mrad": 3.0},
    {"strategy.kind": "baseline"},
    {"campaign.trials_per_cell": 4},
])
def test_a_campaign_reads_no_hidden_truth(watched, over):
    out = twin.campaign.trial_batch(scenario(**over), np.random.default_rng(1), 60)
    assert out["inserted"].any() or over.get("strategy.kind") == "baseline"
    assert watched == [], f"the strategy read hidden fields: {sorted(set(watched))}"


def test_an_interactive_session_reads_no_hidden_truth(watched):
    cell = twin.cell.Cell(scenario(), seed=3)
    assert isinstance(cell.truth, WatchedTruth) and isinstance(cell.state, WatchedState)
    cell.calibrate()
    cell.localize_sniffer()
    cell.localize_hole(0)
    cell.localize_hole(2, guess_mm=[431.0, 1049.0])
    cell.localize_peg()
    cell.put_back()
    cell.insert(1)
    cell.pick()
    cell.put_back()
    assert watched == [], f"the strategy read hidden fields: {sorted(set(watched))}"


def test_strategy_modules_import_no_truth():
    """And statically: no strategy module imports the truth, the oracle or the physics' rules."""
    root = Path(twin.campaign.__file__).parent
    for name in sorted(STRATEGY):
        tree = ast.parse((root / f"{name.split('.')[1]}.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                assert node.module not in ("truth", "guesses", "oracle"), (name, node.module)
                names = {a.name for a in node.names}
                assert not names & {"true_xy", "reported_for_true", "CellTruth"}, (name, names)
