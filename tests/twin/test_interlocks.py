"""Interlocks (twin.interlocks.check_move): a planned straight move is checked
against the cell's geometry before anything moves, on true positions.

The tests place the modules at exact true positions (`place`: the reported
position is set equal to it, which the checks only read for z and the
message), so each boundary is tested to 0.01 mm. Units: mm."""

from __future__ import annotations

import re

import numpy as np
import pytest

from twin.errors import InterlockError
from twin.interlocks import check_move
from twin.model import GRIPPER, SNIFFER, compile_model
from twin.scenario import Scenario, apply_overrides, validate
from twin.state import HELD_PEG, initial_state
from twin.truth import draw


def cell(n: int = 1, seed: int = 1, held: bool = True):
    model = compile_model(validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), {})))
    rng = np.random.default_rng(seed)
    truth = draw(model, rng, n)
    st = initial_state(model, truth, rng)
    if held:  # a peg in the gripper: its tip is at the gripper's height (empty, the fingers are 15 mm higher)
        st.held[:] = HELD_PEG
    return model, truth, st


def place(st, module: int, xy, z: float) -> None:
    st.r[:, module, :2] = xy
    st.r[:, module, 2] = z
    st.p_true[:, module] = xy


def check(model, truth, st, module: int, xy=None, z=None, **kw) -> None:
    """Check a move of `module` to true xy (or to height z) from where it is."""
    r0 = st.r[:, module].copy()
    r1 = r0.copy()
    if xy is not None:
        r1[:, :2] = xy
    if z is not None:
        r1[:, 2] = z
    p1 = np.broadcast_to(np.asarray(xy, dtype=float), (st.batch, 2)) if xy is not None else st.p_true[:, module]
    check_move(model, truth, st, module, r0, r1, p1, **kw)


def reasons(model, truth, st, module: int, **kw) -> list[tuple[list[bool], str]]:
    """What a refuse callback is handed, and proof that it raises nothing."""
    got: list[tuple[list[bool], str]] = []
    check(model, truth, st, module, refuse=lambda mask, why: got.append((mask.tolist(), why)), **kw)
    return got


def plate_centre(truth) -> np.ndarray:
    return truth.holes[0].mean(axis=0)


# each case: how to set the cell up, the move, what would be hit and what the message says
CASES = {
    "z travel": (lambda tr, st: None, GRIPPER, {"z": 120.0}, r"gripper: z 120\.000 mm is outside its travel "
                                                              r"\[0\.0, 100\.0\] mm"),
    "off the platen": (lambda tr, st: None, GRIPPER, {"xy": [50.0, 230.0]},
                       r"120\.0 mm footprint off the 800\.0 x 1300\.0 mm platen"),
    "module footprints": (lambda tr, st: place(st, GRIPPER, [400.0, 230.0], 80.0), SNIFFER, {"xy": [400.0, 340.0]},
                          r"sniffer: move to \(400\.000, 340\.000\) mm would bring its footprint within 5\.0 mm "
                          r"of the gripper module"),
    "cross-beam heads": (lambda tr, st: place(st, GRIPPER, [350.0, 580.0], 20.0), GRIPPER, {"xy": [350.0, 720.0]},
                         r"gripper tip at z 20\.0 mm would hit the cross-beam heads.*within 15\.0 mm of x = 400"),
    "fixture plate": (lambda tr, st: place(st, GRIPPER, plate_centre(tr), 40.0), GRIPPER, {"z": 5.0},
                      r"gripper tip would go down to z 5\.00 mm over the fixture plate"),
    "parts tray": (lambda tr, st: place(st, GRIPPER, tr.bin_pick[0], 40.0), GRIPPER, {"z": 5.0},
                   r"gripper tip would go down to z 5\.00 mm into the parts tray"),
}


@pytest.mark.parametrize("what", list(CASES))
def test_a_refusal_names_what_would_be_hit(what):
    setup, module, move, message = CASES[what]
    model, truth, st = cell()
    setup(truth, st)
    before = st.copy()
    with pytest.raises(InterlockError, match=message):
        check(model, truth, st, module, **move)
    assert reasons(model, truth, st, module, **move) == [([True], what)]
    for name in ("r", "p_true", "clock", "eps"):  # checking moves nothing
        np.testing.assert_array_equal(getattr(st, name), getattr(before, name))
    assert (st.refused == "").all()  # the callback, not the check, decides what a refusal does


@pytest.mark.parametrize("what", ["fixture plate", "parts tray"])
def test_the_step_that_goes_below_the_top_skips_its_own_check(what):
    setup, module, move, _ = CASES[what]
    model, truth, st = cell()
    setup(truth, st)
    check(model, truth, st, module, skip=frozenset({what.split()[-1]}), **move)
    other = {"fixture plate": "tray", "parts tray": "plate"}[what]
    with pytest.raises(InterlockError, match=what):  # skipping the other one does not help
        check(model, truth, st, module, skip=frozenset({other}), **move)


def test_footprint_margin_boundary():
    model, truth, st = cell()
    place(st, GRIPPER, [400.0, 230.0], 80.0)
    reach = model.scenario.modules.footprint_mm + model.scenario.modules.margin_mm  # 125 mm centre to centre
    place(st, SNIFFER, [400.0 + reach + 20.0, 230.0], 80.0)
    check(model, truth, st, SNIFFER, xy=[400.0 + reach + 0.01, 230.0])
    assert reasons(model, truth, st, SNIFFER, xy=[400.0 + reach - 0.01, 230.0]) == [([True], "module footprints")]
    # the other module's settled repeatability offset counts: it truly stands there
    st.eps[:, GRIPPER] = [0.02, 0.0]
    assert reasons(model, truth, st, SNIFFER, xy=[400.0 + reach + 0.01, 230.0]) == [([True], "module footprints")]


@pytest.mark.parametrize("x0,x1", [(650.0, 150.0), (150.0, 650.0)])
def test_the_whole_swept_footprint_is_checked(x0, x1):
    """Both ends 250 mm clear of the gripper, but the path runs through it."""
    model, truth, st = cell()
    place(st, GRIPPER, [400.0, 230.0], 80.0)
    place(st, SNIFFER, [x0, 230.0], 80.0)
    assert reasons(model, truth, st, SNIFFER, xy=[x1, 230.0]) == [([True], "module footprints")]
    place(st, SNIFFER, [x0, 360.0], 80.0)  # the same sweep 130 mm higher in y: clear
    check(model, truth, st, SNIFFER, xy=[x1, 360.0])


@pytest.mark.parametrize("start,end,hit", [
    ((413.0, 580.0), (413.0, 720.0), False),  # through the aperture
    ((416.0, 580.0), (416.0, 720.0), True),  # 1 mm outside it
    ((350.0, 500.0), (350.0, 605.0), False),  # low, but short of the heads in y
    ((300.0, 600.0), (500.0, 600.0), False),  # across in x, short of the heads in y
    ((350.0, 650.0), (360.0, 650.0), True),  # along x between the heads
    ((414.0, 560.0), (400.0, 700.0), False),  # diagonal: inside the aperture wherever it is between the heads
    ((470.0, 560.0), (400.0, 700.0), True),  # diagonal: between the heads at x = 445
    ((400.0, 600.0), (430.0, 700.0), True),  # diagonal: enters in the aperture, leaves the heads at x = 430
])
def test_below_the_heads_a_tool_must_stay_in_the_aperture(start, end, hit):
    model, truth, st = cell()
    place(st, GRIPPER, start, 20.0)
    got = reasons(model, truth, st, GRIPPER, xy=end)
    assert got == ([([True], "cross-beam heads")] if hit else [])
    place(st, GRIPPER, start, 46.0)  # above the heads any path is free
    check(model, truth, st, GRIPPER, xy=end)


def test_the_tool_is_checked_where_it_is_not_where_the_module_is():
    """The peg 3 mm off the gripper axis: an axis 2 mm inside the aperture puts the peg 1 mm outside."""
    model, truth, st = cell()
    place(st, GRIPPER, [413.0, 580.0], 20.0)
    check(model, truth, st, GRIPPER, xy=[413.0, 720.0])
    st.grasp[:] = [3.0, 0.0]
    with pytest.raises(InterlockError, match=r"path x 416\.00\.\.416\.00 mm"):
        check(model, truth, st, GRIPPER, xy=[413.0, 720.0])


def test_plate_rising_is_free_and_crossing_low_is_not():
    model, truth, st = cell()
    c = plate_centre(truth)
    place(st, GRIPPER, c, 5.0)  # down in a hole, after an insertion
    check(model, truth, st, GRIPPER, z=40.0)
    hs = np.asarray(model.scenario.fixture.plate_half_size_mm)
    place(st, GRIPPER, c + [-hs[0] - 5.0, 0.0], 5.0)  # beside the plate, low
    check(model, truth, st, GRIPPER, z=2.0)  # going lower beside it hits nothing
    with pytest.raises(InterlockError, match="fixture plate"):  # but across it, it would
        check(model, truth, st, GRIPPER, xy=c + [hs[0] + 5.0, 0.0])


def test_per_trial_mask_and_count():
    """A batch of four, two of which would leave the platen: the callback gets
    exactly those two; raised, the message counts them and names the first."""
    model, truth, st = cell(n=4)
    xy = np.array([[400.0, 230.0], [30.0, 230.0], [420.0, 230.0], [400.0, 1270.0]])
    got = reasons(model, truth, st, GRIPPER, xy=xy)
    assert got == [([False, True, False, True], "off the platen")]
    with pytest.raises(InterlockError, match=re.escape("target (30.000, 230.000) mm") + ".*in 2 of 4 trials"):
        check(model, truth, st, GRIPPER, xy=xy)


def test_trials_already_refused_are_not_checked():
    model, truth, st = cell(n=4)
    xy = np.array([[400.0, 230.0], [30.0, 230.0], [420.0, 230.0], [400.0, 1270.0]])
    st.refuse(np.arange(4) == 1, "earlier")
    assert reasons(model, truth, st, GRIPPER, xy=xy) == [([False, False, False, True], "off the platen")]
    with pytest.raises(InterlockError, match=re.escape("target (400.000, 1270.000) mm") + ".*in 1 of 4 trials"):
        check(model, truth, st, GRIPPER, xy=xy)
    st.refuse(np.arange(4) == 3, "earlier")
    check(model, truth, st, GRIPPER, xy=xy)
    assert reasons(model, truth, st, GRIPPER, xy=xy) == []
