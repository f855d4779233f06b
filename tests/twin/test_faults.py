"""Injected faults (beyond the paper) and whether the strategy sees them."""

from __future__ import annotations

import numpy as np

from twin.campaign import trial_batch
from twin.scenario import Scenario, apply_overrides, validate


def run(n=200, seed=4, **over):
    # the pick point's guess is exact here, so no pick misses its peg: every sensing
    # failure below is the fault's (tests/twin/test_picks.py covers missed picks)
    sc = validate(apply_overrides(Scenario().model_dump(exclude={"rows"}),
                                  {"strategy.cylinder_fit": "lsq", "bin.guess_error_mm": 0.0, **over}))
    return trial_batch(sc, np.random.default_rng(seed), n)


def test_every_reading_dropped_is_seen_and_nothing_inserts_blind():
    out = run(n=50, **{"faults.drop_reading_p": 1.0})
    assert out["sensing_failed"].all() and not out["inserted"].any()
    assert np.isnan(out["insertion"]).all()  # no informed insertion to measure


def test_a_few_dropped_readings_are_seen():
    base, faulty = run(), run(**{"faults.drop_reading_p": 0.02})
    assert not base["sensing_failed"].any()
    assert 0 < faulty["sensing_failed"].sum() < 200
    assert not (faulty["inserted"] & faulty["sensing_failed"]).any()


def test_a_knocked_beam_shows_in_the_pass_residual():
    base, faulty = run(), run(**{"faults.beam_bump_mrad": 20.0})
    assert base["pass_flagged"].mean() < 0.05
    assert faulty["pass_flagged"].mean() > 0.5
    assert np.nanmean(faulty["insertion"]) > np.nanmean(base["insertion"])


def test_a_slipped_peg_goes_unseen_and_misses_by_the_slip():
    base, faulty = run(), run(**{"faults.peg_slip_um": 30.0})
    assert not faulty["sensing_failed"].any() and not faulty["pass_flagged"].any()
    assert faulty["inserted"].mean() < base["inserted"].mean()
    grow = np.nanmedian(faulty["insertion"]) - np.nanmedian(base["insertion"])
    assert 0.015 < grow < 0.035  # mm: about the 30 um slip
