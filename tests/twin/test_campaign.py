"""Campaigns: statistics, determinism, cells shared by trials, the baseline."""

from __future__ import annotations

import json

import numpy as np
import pytest

from twin.batch import repeat
from twin.budget import TERMS, error_budget
from twin.campaign import run_campaign, trial_batch, wilson
from twin.scenario import Scenario, apply_overrides, validate


def scenario(**over) -> Scenario:
    return validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), over))


def test_wilson_interval():
    lo, hi = wilson(99, 100)
    assert lo == pytest.approx(0.9455, abs=1e-3) and hi == pytest.approx(0.9982, abs=1e-3)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == pytest.approx(1.0)
    lo, hi = wilson(50, 100)
    assert lo < 0.5 < hi and hi - 0.5 == pytest.approx(0.5 - lo, abs=1e-9)


def test_campaign_json_is_reproducible():
    sc = Scenario.model_validate({"rows": [{"label": "a", "set": {"hole.clearance_um": 25.0}},
                                           {"label": "b", "set": {"hole.clearance_um": 60.0}}]})
    a = json.dumps(run_campaign(sc, trials=40, seed=3))
    assert a == json.dumps(run_campaign(sc, trials=40, seed=3))
    assert a != json.dumps(run_campaign(sc, trials=40, seed=4))
    rows = json.loads(a)["rows"]
    assert [r["clearance_um"] for r in rows] == [25.0, 60.0]
    assert rows[1]["successful"] >= rows[0]["successful"]  # a looser fit cannot do worse on the same draws


def test_trials_of_a_cell_share_its_truth_and_setup():
    sc = scenario(**{"campaign.trials_per_cell": 5})
    out = trial_batch(sc, np.random.default_rng(0), 12)
    assert out["inserted"].shape == (12,)
    a = np.arange(6).reshape(3, 2)
    assert np.array_equal(repeat(a, 5, 12), np.repeat(a, 5, axis=0)[:12])
    # the sniffer's error is the cell's (localized once), the hole's is each trial's own
    s = out["sniffer"]
    assert np.all(s[:5] == s[0]) and np.all(s[5:10] == s[5]) and s[0] != s[5]
    assert len(set(np.round(out["hole"][:5], 12))) == 5


def test_baseline_without_sensing_fails():
    out = trial_batch(scenario(**{"strategy.kind": "baseline"}), np.random.default_rng(1), 200)
    assert out["inserted"].mean() < 0.05
    # it picks at the drawing's bin point: most picks miss the displaced peg (it cannot tell)
    assert out["pick_missed"].mean() > 0.8
    assert np.nanmedian(out["insertion"]) > 1.0  # mm: the unknown offsets and displacements


def test_sensing_beats_baseline_and_errors_are_micrometres():
    out = trial_batch(scenario(), np.random.default_rng(2), 400)
    assert out["inserted"].mean() > 0.85
    for k in ("sniffer", "hole", "peg", "insertion"):
        assert np.nanmedian(out[k]) < 0.01, k  # mm (nan: a trial that declined, e.g. a missed pick)


def test_error_budget_shares():
    b = error_budget(scenario(), trials=300, seed=5)
    assert {r["term"] for r in b["terms"]} == set(TERMS)
    assert b["all_terms_off"]["rms_um"] < 0.1 < b["full"]["rms_um"]
    for r in b["terms"]:
        assert r["without"]["rms_um"] <= b["full"]["rms_um"] * 1.2
