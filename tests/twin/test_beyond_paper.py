"""The beyond-the-paper strategy ("informed_plus"): its fits recover what they
fit, its covariances predict its errors, it beats the paper's strategy on the
same cell, and a slipped peg is caught by the re-pass."""

import numpy as np
import pytest

from twin.calibration import calibrate
from twin.campaign import trial_batch
from twin.executor import Executor
from twin.lsq import circle, miss_probability
from twin.model import compile_model
from twin.scenario import load, row_scenario
from twin.state import initial_state
from twin.strategy import run
from twin.truth import draw

NOISELESS = {"crossbeam.edge_noise_um": 0.0, "modules.pass_jitter_um": 0.0, "crossbeam.latency_min_us": 35.0,
             "crossbeam.latency_max_us": 35.0, "modules.repeatability_um": 0.0}


def test_the_circle_fit_covariance_matches_its_scatter():
    rng = np.random.default_rng(3)
    th = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    u = np.stack([np.cos(th), np.sin(th)], axis=-1)
    pts = np.array([400.0, 1050.0]) + 3.19 * u + rng.normal(0, 0.002, (20000, 8, 1)) * u
    fit = circle(pts, np.ones((20000, 8), bool), 0.002)
    scatter = fit["centre"].std(axis=0)
    predicted = np.sqrt(np.diagonal(fit["cov"][0]))
    assert np.allclose(scatter, predicted, rtol=0.03), (scatter, predicted)
    assert abs(fit["chi2"].mean() / fit["dof"][0] - 1.0) < 0.03


def test_the_miss_probability_matches_sampling():
    cov = np.array([[[9e-6, 2e-6], [2e-6, 2e-6]]])
    e = np.random.default_rng(4).multivariate_normal([0, 0], cov[0], 400_000)
    sampled = (np.hypot(*e.T) > 0.005).mean()
    assert miss_probability(cov, 0.005)[0] == pytest.approx(sampled, rel=0.02)


def test_the_calibration_recovers_the_gripper_tooth_error_without_noise():
    sc = load("scenarios/paper-1993.toml", {"strategy.kind": "informed_plus", **NOISELESS})
    model = compile_model(sc)
    rng = np.random.default_rng(5)
    truth = draw(model, rng, 200)
    st = initial_state(model, truth, rng)
    cal = run(calibrate(Executor(model, truth, st, rng, per_trial=True)))
    a, ph = truth.tooth_amp, truth.tooth_phase[:, 0]
    true = np.stack([a * np.cos(ph[:, 0]), a * np.sin(ph[:, 0]), a * np.cos(ph[:, 1]), a * np.sin(ph[:, 1])], -1)
    err_um = np.sqrt(np.mean((cal.tooth.coef - true) ** 2, axis=0)) * 1e3
    assert np.all(err_um < 0.1), err_um  # of a 2 um amplitude (hysteresis and field left on)


@pytest.fixture(scope="module")
def campaigns():
    out = {}
    for kind in ("informed", "informed_plus"):
        sc = load("scenarios/paper-1993.toml", {"strategy.kind": kind})
        out[kind] = trial_batch(sc, np.random.default_rng(11), 1500)
    return out


def test_the_preset_beats_the_paper_on_the_same_cell_within_a_fifth_more_time(campaigns):
    paper, plus = campaigns["informed"], campaigns["informed_plus"]
    rms = {k: np.sqrt(np.nanmean(v["insertion"] ** 2)) for k, v in campaigns.items()}
    assert rms["informed_plus"] < 0.8 * rms["informed"], rms
    assert plus["inserted"].mean() > paper["inserted"].mean() + 0.01
    assert np.nanmean(plus["t_total"]) <= 1.2 * np.nanmean(paper["t_total"])


@pytest.mark.parametrize("what", ["sniffer", "hole", "peg", "insertion"])
def test_each_estimates_predicted_sigma_matches_its_error_within_a_fifth(campaigns, what):
    # the sniffer's and the peg's against the truth count the calibration's own error at C
    # (`twin.uncertainty.world_cov`); the insertion's, in which it cancels, does not
    out = campaigns["informed_plus"]
    ok = np.isfinite(out[f"sigma_{what}"]) & np.isfinite(out[what])
    ratio = np.sqrt(np.mean(out[what][ok] ** 2)) / np.sqrt(np.mean(out[f"sigma_{what}"][ok] ** 2))
    assert 0.8 <= ratio <= 1.2, ratio


def test_a_slipped_peg_is_caught_by_the_repass_and_not_inserted_on():
    sc = load("scenarios/paper-1993.toml", {"strategy.kind": "informed_plus", "faults.peg_slip_um": 10.0})
    out = trial_batch(sc, np.random.default_rng(12), 600)
    assert out["flagged"].mean() >= 0.93  # (>= 95% over faults.toml's 1000 trials below; 95.9% over 4000)
    assert out["inserted"].mean() >= 0.99  # the re-pass measured the peg where it now is
    clean = trial_batch(load("scenarios/paper-1993.toml", {"strategy.kind": "informed_plus"}),
                        np.random.default_rng(12), 600)
    assert clean["flagged"].mean() <= 0.01  # (faults.toml's 4000-trial row: 0.5%)


@pytest.fixture(scope="module")
def faults():
    sc = load("scenarios/faults.toml")
    return {row.label: trial_batch(row_scenario(sc, row), np.random.default_rng(13), 1000) for row in sc.rows
            if "paper strategy" not in row.label}


@pytest.mark.parametrize("fault", ["1% of readings dropped", "beam N knocked 3 mrad", "peg slips 10 um"])
def test_each_fault_is_detected_where_it_acts(faults, fault):
    out = faults[fault]
    acted = out["fault_acted"]
    assert acted.sum() > 500
    assert (out["flagged"] & acted).sum() >= 0.95 * acted.sum()


def test_fault_free_trials_raise_few_false_alarms_and_a_real_missed_pick_is_no_false_alarm(faults):
    out = faults["no fault"]
    assert not out["fault_acted"].any()
    assert out["flagged"].mean() <= 0.01
    # a pick that truly missed (the pass saw no peg) is flagged rightly: with no other check, no alarm
    others = np.logical_or.reduce([v for k, v in out.items() if k.startswith("check_") and k != "check_pick_missed"])
    only_missed = out["check_pick_missed"] & ~others
    assert only_missed.any() and not out["flagged"][only_missed].any()


def test_a_lost_reading_is_seen_by_the_level_check():
    # every edge the controller misses leaves the sensor's level and the edges heard disagreeing
    sc = load("scenarios/paper-1993.toml", {"strategy.kind": "informed_plus", "faults.drop_reading_p": 0.05})
    out = trial_batch(sc, np.random.default_rng(14), 300)
    assert out["fault_acted"].mean() > 0.9
    assert out["check_lost_reading"][out["fault_acted"]].mean() > 0.97


def test_the_cell_reports_each_estimates_sigma_and_the_miss_probability():
    from twin.cell import Cell
    cell = Cell(load("scenarios/beyond-paper.toml"))
    cell.calibrate()
    rep = cell.insert(0)
    for est in (rep["target"], rep["hole_estimate"], rep["peg_estimate"], rep["sniffer_estimate"]):
        s, e = est["sigma_um"], est["ellipse_um"]
        assert 0.3 < s["radial"] < 10.0
        assert s["radial"] ** 2 == pytest.approx(s["x"] ** 2 + s["y"] ** 2, rel=1e-3)
        assert e["major"] >= e["minor"] > 0 and e["major"] ** 2 + e["minor"] ** 2 == pytest.approx(
            s["radial"] ** 2, rel=1e-3)
    assert 0.0 <= rep["target"]["p_miss"] < 0.05
