"""Beyond the paper: the least-squares cylinder fit and its uncertainty."""

from __future__ import annotations

import numpy as np

from twin import oracle
from twin.calibration import calibrate
from twin.executor import Executor
from twin.model import SNIFFER, compile_model
from twin.scenario import Scenario, apply_overrides, validate
from twin.state import TOOL_SNIFFER, initial_state
from twin.strategy import pass_beams, run
from twin.truth import draw

NOISELESS = {"crossbeam.edge_noise_um": 0.0, "modules.pass_jitter_um": 0.0, "modules.repeatability_um": 0.0,
             "crossbeam.latency_min_us": 0.0, "crossbeam.latency_max_us": 0.0, "crossbeam.hysteresis_um": 0.0,
             "modules.tooth_amplitude_um": 0.0, "platen.field_amplitude_um": 0.0, "platen.scale_ppm": 0.0,
             "modules.scale_ppm": 0.0}


def sniffer_passes(over: dict, n: int, seed: int):
    sc = validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), {"strategy.cylinder_fit": "lsq", **over}))
    model = compile_model(sc)
    rng = np.random.default_rng(seed)
    truth = draw(model, rng, n)
    st = initial_state(model, truth, rng)
    ex = Executor(model, truth, st, rng)
    run(calibrate(ex))
    est = run(pass_beams(ex, TOOL_SNIFFER, "setup"))
    c_world = oracle.c_origin_world(truth, st.estimates["calibration"], *st.hidden["calibration"])
    true_c = oracle.at_c(truth, SNIFFER, c_world, truth.sniffer_offset)
    return est, true_c


def test_lsq_is_exact_without_noise():
    est, true_c = sniffer_passes(NOISELESS, 64, 1)
    err = np.hypot(est["x"] - true_c[:, 0], est["y"] - true_c[:, 1])
    assert err.max() < 1e-5  # mm: 0.01 um
    assert np.allclose(est["diameter"], 3.0, atol=1e-5)
    assert est["residual_rms"].max() < 1e-5


def test_lsq_covariance_matches_the_scatter():
    # only the per-switch noise the covariance models: edge noise, jitter, latency spread
    quiet_systematics = {k: v for k, v in NOISELESS.items() if k not in (
        "crossbeam.edge_noise_um", "modules.pass_jitter_um", "crossbeam.latency_min_us",
        "crossbeam.latency_max_us", "crossbeam.hysteresis_um")}
    est, true_c = sniffer_passes(quiet_systematics, 3000, 2)
    d = np.stack([est["x"] - true_c[:, 0], est["y"] - true_c[:, 1]], axis=-1)
    d = d - d.mean(axis=0)  # latency and hysteresis shift every pass alike
    emp = np.cov(d.T)
    pred = est["cov"].mean(axis=0)
    # the calibration's own scatter adds to the pass's; the prediction is the pass's alone
    assert 0.8 < emp[0, 0] / pred[0, 0] < 2.0 and 0.8 < emp[1, 1] / pred[1, 1] < 2.0


def test_latency_compensation_removes_the_mean_latency():
    # a spread latency (20-50 us), nothing else: the pass's bias is v * mean latency in +y
    only_latency = {**NOISELESS, "crossbeam.latency_min_us": 20.0, "crossbeam.latency_max_us": 50.0}
    for fit in ("paper", "lsq"):
        plain, truth = sniffer_passes({**only_latency, "strategy.cylinder_fit": fit}, 1500, 3)
        comp, truth_c = sniffer_passes({**only_latency, "strategy.cylinder_fit": fit,
                                        "strategy.latency_compensation": True}, 1500, 3)
        # the calibration is compensated too, so C's origin itself moves by the bias:
        # compare each against its own truth
        bias_plain = np.mean(plain["y"] - truth[:, 1]) * 1e3
        bias_comp = np.mean(comp["y"] - truth_c[:, 1]) * 1e3
        assert abs(bias_comp) < 0.1, (fit, bias_comp)
        # without compensation the pass and the calibration share the bias along M's
        # normal, which is all the paper's y uses: ~0 on average. The calibration
        # crosses each diagonal along its normal while a pass crosses it along y, so
        # their biases differ by v * latency * (1 - cos theta) on N and P, which the
        # least-squares y feels (~0.6 um at 100 mm/s; alike for sniffer and peg)
        if fit == "paper":
            assert abs(bias_plain) < 0.3, bias_plain
        else:
            expect = 100.0 * 35e-6 * 1e3 * (1 - np.cos(np.radians(37.5)))
            assert 0.3 * expect < abs(bias_plain) < 1.5 * expect, (bias_plain, expect)
