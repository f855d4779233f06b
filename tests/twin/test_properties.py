"""End-to-end physical properties through the real executor and strategy.

Each test builds scenarios from the defaults with dotted overrides, runs small
batches (B = 32..128) of whole cells (calibration, the sniffer's localization,
one insertion cycle) and checks a law of the physics against the oracle:
exactness when every error term is zero, translation invariance, cancellation
of latency and hysteresis biases between passes at one speed (and not between
passes at different speeds), calibration accuracy, the spiral search's reach,
and determinism. Errors are mm unless a name says um.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twin import oracle
from twin.calibration import calibrate
from twin.campaign import trial_batch
from twin.cycle import insertion_cycle, setup
from twin.executor import Executor
from twin.localize import cylinder_from_pass
from twin.model import GRIPPER, SNIFFER, compile_model
from twin.scenario import Scenario, apply_overrides, validate
from twin.search import spiral_vertices
from twin.spiral import spiral
from twin.state import TOOL_HELD, TOOL_SNIFFER, initial_state
from twin.strategy import pass_beams, pass_z, pass_zone, pick, rise, run, sniff_hole
from twin.truth import draw, true_xy

UM = 1e-3
TOL = 0.01 * UM  # "agree to < 0.01 um"

RANDOM_ZERO = {
    "crossbeam.edge_noise_um": 0.0, "sniffer.edge_noise_um": 0.0,
    "modules.repeatability_um": 0.0, "modules.pass_jitter_um": 0.0,
    "crossbeam.latency_min_us": 0.0, "crossbeam.latency_max_us": 0.0,
    "crossbeam.hysteresis_um": 0.0, "sniffer.hysteresis_um": 0.0,
}
SYSTEMATIC_ZERO = {
    "platen.field_amplitude_um": 0.0, "modules.tooth_amplitude_um": 0.0,
    "platen.scale_ppm": 0.0, "modules.scale_ppm": 0.0,
}
NOISELESS = {**RANDOM_ZERO, **SYSTEMATIC_ZERO}


#: the pick point's guess is exact in these tests: a pick that misses its peg (beyond the
#: capture radius) leaves nothing to localize; tests/twin/test_picks.py covers that
EXACT_PICK = {"bin.guess_error_mm": 0.0}


def scenario(overrides: dict | None = None, **more) -> Scenario:
    return validate(apply_overrides(Scenario().model_dump(exclude={"rows"}),
                                    {**EXACT_PICK, **(overrides or {}), **more}))


def with_latency(base: dict, us: float, **more) -> Scenario:
    return scenario(base, **{"crossbeam.latency_min_us": us, "crossbeam.latency_max_us": us}, **more)


def start(sc: Scenario, seed: int, n: int):
    model = compile_model(sc)
    rng = np.random.default_rng(seed)
    truth = draw(model, rng, n)
    st = initial_state(model, truth, rng)
    return model, truth, st, Executor(model, truth, st, rng)


def whole_cell(sc: Scenario, seed: int, n: int, cycle_sc: Scenario | None = None) -> dict:
    """Calibrate, localize the sniffer, run one insertion cycle (optionally with a
    second executor whose scenario differs, e.g. in pass speed); estimates and
    their errors against the oracle, as twin.campaign.trial_batch computes them."""
    model, truth, st, ex = start(sc, seed, n)
    run(calibrate(ex))
    setup(ex)
    if cycle_sc is not None:
        ex = Executor(compile_model(cycle_sc), truth, st, ex.rng)
    hole = np.arange(n) % model.n_holes
    res = insertion_cycle(ex, hole)
    cal = st.estimates["calibration"]
    c_world = oracle.c_origin_world(truth, cal, *st.hidden["calibration"])
    sm = model.sniffer_module
    c_s = np.stack([st.estimates["sniffer"]["x"], st.estimates["sniffer"]["y"]], -1)
    c_g = np.stack([res["peg"]["x"], res["peg"]["y"]], -1)
    h_s = res["hole"]["centre"]
    return {
        "c_s": c_s, "c_g": c_g, "h_s": h_s,
        "err_s": c_s - oracle.at_c(truth, sm, c_world, truth.sniffer_offset),
        "err_g": c_g - oracle.at_c(truth, GRIPPER, c_world, st.grasp),
        "err_h": h_s - oracle.hole_at(truth, sm, hole, truth.sniffer_offset),
        "miss": res["outcome"]["miss"], "inserted": res["outcome"]["inserted"],
    }


def um_stats(x: np.ndarray) -> str:
    x = np.asarray(x) / UM
    return f"mean {x.mean():.4g} p95 {np.percentile(x, 95):.4g} max {x.max():.4g} um"


# ---- exactness without error terms -------------------------------------------------------------
@pytest.fixture(scope="module")
def noiseless_batch():
    sc = scenario(NOISELESS)
    assert sc.hole.clearance_um == 25.0
    return trial_batch(sc, np.random.default_rng(2024), 128)


def test_noiseless_localization_is_exact(noiseless_batch):
    for name in ("sniffer", "hole", "peg"):
        assert noiseless_batch[name].max() < TOL, (name, um_stats(noiseless_batch[name]))


def test_noiseless_every_insertion_succeeds_at_25_um(noiseless_batch):
    assert noiseless_batch["inserted"].all(), int((~noiseless_batch["inserted"]).sum())
    assert noiseless_batch["insertion"].max() < TOL


def test_shared_linear_platen_errors_cancel_exactly():
    """The platen's rotation and scale are shared by both modules and linear, so
    a differential strategy cancels them exactly (the default rotation of +-1 mrad
    is on in every noiseless run; here the scale too, at 10x its default)."""
    out = trial_batch(scenario(NOISELESS, **{"platen.scale_ppm": 300.0}),
                      np.random.default_rng(3), 64)
    for name in ("sniffer", "hole", "peg", "insertion"):
        assert out[name].max() < TOL, (name, um_stats(out[name]))


@pytest.mark.parametrize("term", ["platen.field_amplitude_um", "modules.tooth_amplitude_um", "modules.scale_ppm"])
def test_each_unshared_systematic_term_shows_in_the_insertion(term):
    """Terms that differ between the two modules or between the cross-beam and
    the hole (field, microstepping tooth error, per-module scale) do not cancel:
    switching one on alone moves the insertion by more than 0.01 um."""
    on = {k: v for k, v in NOISELESS.items() if k != term}
    out = trial_batch(scenario(on), np.random.default_rng(4), 64)
    assert out["insertion"].max() > TOL, um_stats(out["insertion"])
    print(f"only {term}: insertion {um_stats(out['insertion'])}")


def test_errors_shrink_as_noise_goes_to_zero(noiseless_batch):
    """Same seed, so the same cells: adding zero-mean random noise to a systematic
    error b can only grow the mean error (E|b + n| >= |b|, the norm is convex)."""
    rng = lambda: np.random.default_rng(2024)
    systematic = trial_batch(scenario(RANDOM_ZERO), rng(), 128)
    full = trial_batch(scenario(), rng(), 128)
    for name in ("sniffer", "hole", "peg", "insertion"):
        assert noiseless_batch[name].mean() < systematic[name].mean() < full[name].mean(), name
        print(f"{name:9s} systematic only: {um_stats(systematic[name])};  defaults: {um_stats(full[name])}")
    print(f"inserted: systematic only {systematic['inserted'].mean():.3f}, defaults {full['inserted'].mean():.3f}")


# ---- translating the whole cell -------------------------------------------------------------------
def translated(sc: Scenario, dx: float, dy: float) -> Scenario:
    """Every position of the cell moved by (dx, dy) mm."""
    d = sc.model_dump(exclude={"rows"})
    t = np.array([dx, dy])
    mv = lambda p: [float(v) for v in np.asarray(p) + t]
    d["fixture"]["holes_mm"] = [mv(h) for h in d["fixture"]["holes_mm"]]
    d["bin"]["pick_mm"] = mv(d["bin"]["pick_mm"])
    for b in ("m", "n", "p"):
        d["crossbeam"][b]["through_mm"] = mv(d["crossbeam"][b]["through_mm"])
    for m in ("gripper", "sniffer"):
        d["modules"][m]["home_mm"] = mv(d["modules"][m]["home_mm"])
    d["crossbeam"]["aperture_center_x_mm"] += dx
    d["crossbeam"]["keepout_y_mm"] = [v + dy for v in d["crossbeam"]["keepout_y_mm"]]
    return validate(d)


def assert_same_differences(a: dict, b: dict) -> None:
    np.testing.assert_allclose(b["h_s"] - b["c_s"], a["h_s"] - a["c_s"], rtol=0, atol=TOL)  # Delta
    np.testing.assert_allclose(b["c_g"] - b["c_s"], a["c_g"] - a["c_s"], rtol=0, atol=TOL)
    np.testing.assert_allclose(b["miss"], a["miss"], rtol=0, atol=TOL)
    np.testing.assert_array_equal(b["inserted"], a["inserted"])


@pytest.mark.parametrize("shift", [(20.0, 0.0), (0.0, -30.0), (-25.0, 40.0)])
def test_translation_changes_no_measured_difference(shift):
    sc = scenario(NOISELESS)
    assert_same_differences(whole_cell(sc, 8, 64), whole_cell(translated(sc, *shift), 8, 64))


@pytest.mark.parametrize("shift", [(20.0, 0.0), (0.0, -30.0), (-25.0, 40.0)])
def test_translation_with_noise_same_seed_same_draws(shift):
    """With every random term on, the same seed draws the same noise; when the
    platen map commutes with the translation (no rotation, no position-dependent
    field or tooth error, no scale) the measured differences are identical too."""
    sc = scenario(SYSTEMATIC_ZERO, **{"platen.rotation_mrad": 0.0})
    assert_same_differences(whole_cell(sc, 9, 64), whole_cell(translated(sc, *shift), 9, 64))


# ---- latency and hysteresis biases -----------------------------------------------------------------
def test_constant_latency_cancels_between_passes_at_one_speed():
    """50 us on every switch, +y passes at one speed: the sniffer's and the peg's
    localizations carry the same bias, so C_g - C_s is what it is without latency."""
    a = whole_cell(scenario(NOISELESS), 12, 64)
    b = whole_cell(with_latency(NOISELESS, 50.0), 12, 64)
    np.testing.assert_allclose(b["err_g"], b["err_s"], rtol=0, atol=TOL)
    np.testing.assert_allclose(b["c_g"] - b["c_s"], a["c_g"] - a["c_s"], rtol=0, atol=TOL)
    assert b["inserted"].all()


def test_latency_at_another_speed_does_not_cancel():
    """The peg's pass at 200 mm/s, the sniffer's at 100: the peg's latency bias is
    (200 - 100) mm/s x 50 us = 5 um larger, along +y, and the insertion misses by it."""
    lat_s, v2 = 50e-6, 200.0
    sc = with_latency(NOISELESS, lat_s * 1e6)
    same = whole_cell(sc, 13, 64)
    fast = whole_cell(sc, 13, 64, cycle_sc=with_latency(NOISELESS, lat_s * 1e6, **{"motion.pass_speed_mm_s": v2}))
    dv = v2 - sc.motion.pass_speed_mm_s
    expect = np.array([0.0, dv * lat_s])
    np.testing.assert_allclose(fast["err_g"] - fast["err_s"], np.broadcast_to(expect, (64, 2)), rtol=0, atol=TOL)
    np.testing.assert_allclose((fast["c_g"] - fast["c_s"]) - (same["c_g"] - same["c_s"]),
                               np.broadcast_to(expect, (64, 2)), rtol=0, atol=TOL)
    # the miss, in true work-surface coordinates, moves by the same 5 um (rotated by the platen's phi)
    shift = np.linalg.norm(fast["miss"] - same["miss"], axis=-1)
    np.testing.assert_allclose(shift, dv * lat_s, rtol=0, atol=TOL + 5e-3 * dv * lat_s)


def test_peg_pass_speed_setting_does_not_cancel():
    """The same through the scenario's own knob, motion.peg_pass_speed_mm_s."""
    lat_s = 50e-6
    fast = whole_cell(with_latency(NOISELESS, lat_s * 1e6, **{"motion.peg_pass_speed_mm_s": 250.0}), 14, 32)
    np.testing.assert_allclose(fast["err_g"] - fast["err_s"], np.broadcast_to([0.0, 150.0 * lat_s], (32, 2)),
                               rtol=0, atol=TOL)


@pytest.fixture(scope="module")
def staged():
    """A noiseless calibrated cell, sniffer localized, peg in the gripper: each pass
    test runs single passes from copies of this state."""
    _, truth, st, ex = start(scenario(NOISELESS), 21, 32)
    run(calibrate(ex))
    setup(ex)
    run(pick(ex))
    return truth, st


def one_pass(sc: Scenario, truth, st, tool: int) -> dict:
    ex = Executor(compile_model(sc), truth, st.copy(), np.random.default_rng(0))
    est = run(pass_beams(ex, tool, "setup"))
    assert est["ok"].all()
    return est


@pytest.mark.parametrize("tool", [TOOL_SNIFFER, TOOL_HELD])
@pytest.mark.parametrize("v,lat_us", [(100.0, 50.0), (200.0, 50.0), (100.0, 20.0)])
def test_latency_bias_is_speed_times_latency_along_y(staged, tool, v, lat_us):
    """The same pass with and without a constant latency: the estimate moves by
    v * latency along +y (the pass direction) and not at all in x or diameter,
    for the 3.0 mm sniffer tip and the 6.35 mm peg alike."""
    truth, st = staged
    ref = one_pass(scenario(NOISELESS, **{"motion.pass_speed_mm_s": v}), truth, st, tool)
    lat = one_pass(with_latency(NOISELESS, lat_us, **{"motion.pass_speed_mm_s": v}), truth, st, tool)
    np.testing.assert_allclose(lat["x"] - ref["x"], 0.0, atol=TOL)
    np.testing.assert_allclose(lat["y"] - ref["y"], v * lat_us * 1e-6, atol=TOL)
    np.testing.assert_allclose(lat["diameter"] - ref["diameter"], 0.0, atol=TOL)
    # latency compensation removes a known constant latency exactly
    comp = one_pass(with_latency(NOISELESS, lat_us, **{"motion.pass_speed_mm_s": v,
                                                       "strategy.latency_compensation": True}), truth, st, tool)
    np.testing.assert_allclose(comp["x"] - ref["x"], 0.0, atol=TOL)
    np.testing.assert_allclose(comp["y"] - ref["y"], 0.0, atol=TOL)


@pytest.mark.parametrize("tool", [TOOL_SNIFFER, TOOL_HELD])
def test_hysteresis_bias_is_the_same_for_every_tool(staged, tool):
    """Hysteresis h (half-width hh = h / 2) delays both switches of a beam along
    the motion: its break/make midpoint moves by hh / (n . w) (n . w = cos of the
    beam's angle to the true pass direction, times the platen and module scale),
    its span not at all. Through equations 1-4 that is a fixed (x, y) shift,
    independent of the tool's radius, so it cancels between the sniffer and the peg."""
    truth, st = staged
    ref = one_pass(scenario(NOISELESS), truth, st, tool)
    hyst = 3.0
    got = one_pass(scenario(NOISELESS, **{"crossbeam.hysteresis_um": hyst}), truth, st, tool)
    hh = 0.5 * hyst * UM
    module = GRIPPER if tool == TOOL_HELD else SNIFFER
    # n . w for a reported +y step: the true step is R(phi)(1 + s_G) diag(1 + s_i) (0, 1)
    step = (1 + truth.scale[:, None]) * (1 + truth.mod_scale[:, module, 1:2]) * np.stack(
        [-np.sin(truth.phi), np.cos(truth.phi)], -1)
    n = np.stack([-np.sin(truth.beam_angle), np.cos(truth.beam_angle)], -1)
    ndotw = np.sum(n * step[:, None, :], axis=-1)  # (B, 3)
    shift = np.repeat((hh / ndotw)[..., None], 2, axis=-1)  # (B, 3, 2) both switches of each beam
    cal = st.estimates["calibration"]
    x0 = np.zeros(truth.batch)
    expect = {k: cylinder_from_pass(shift, x0, cal)[k] - cylinder_from_pass(np.zeros_like(shift), x0, cal)[k]
              for k in ("x", "y")}
    np.testing.assert_allclose(got["x"] - ref["x"], expect["x"], atol=TOL)
    np.testing.assert_allclose(got["y"] - ref["y"], expect["y"], atol=TOL)
    np.testing.assert_allclose(got["diameter"] - ref["diameter"], 0.0, atol=TOL)
    assert np.abs(expect["y"] - hh).max() < 0.05 * hh  # mostly along y: M's midpoint moves by hh


def reverse_pass(sc: Scenario, truth, st, tool: int) -> dict:
    """A -y pass through the beams at pass speed (the strategy only passes along
    +y): Algorithm 1 on its readings, which do not depend on the direction."""
    ex = Executor(compile_model(sc), truth, st.copy(), np.random.default_rng(0))
    module = GRIPPER if tool == TOOL_HELD else SNIFFER
    x, y0, y1 = pass_zone(ex, tool)
    vp = sc.motion.pass_speed_mm_s
    xy = lambda y: np.tile([x, y], (truth.batch, 1))
    run(rise(ex, module, "setup"))
    ex.move(module, xy=xy(y1 + 30.0))
    ex.move(module, z=pass_z(ex, tool))
    ex.move(module, xy=xy(y1), v1=vp)
    mv = ex.move(module, xy=xy(y0), speed=vp, v0=vp, v1=vp)
    lat = mv.beams[tool]
    assert lat.valid.all()
    return cylinder_from_pass(lat.r_latch[..., 1], np.full(truth.batch, x), st.estimates["calibration"])


@pytest.mark.parametrize("tool", [TOOL_SNIFFER, TOOL_HELD])
def test_reversing_a_pass_mirrors_the_biases(staged, tool):
    """Along -y the latency and hysteresis biases flip sign: a +y and a -y pass
    of the same object differ by twice the bias, and their mean is unbiased."""
    truth, st = staged
    lat_us, hyst = 50.0, 3.0
    clean = scenario(NOISELESS)
    biased = with_latency(NOISELESS, lat_us, **{"crossbeam.hysteresis_um": hyst})
    fwd0, fwd = one_pass(clean, truth, st, tool), one_pass(biased, truth, st, tool)
    rev0, rev = reverse_pass(clean, truth, st, tool), reverse_pass(biased, truth, st, tool)
    for k in ("x", "y"):  # without biases both directions measure the same point
        np.testing.assert_allclose(rev0[k], fwd0[k], atol=TOL)
        np.testing.assert_allclose(rev[k] - rev0[k], -(fwd[k] - fwd0[k]), atol=TOL)
        np.testing.assert_allclose(0.5 * (fwd[k] + rev[k]), fwd0[k], atol=TOL)
    v = clean.motion.pass_speed_mm_s
    assert np.abs((fwd["y"] - fwd0["y"]) - (v * lat_us * 1e-6 + 0.5 * hyst * UM)).max() < 0.05 * hyst * UM


# ---- calibration --------------------------------------------------------------------------------------
def calibrated(sc: Scenario, seed: int, n: int):
    _, truth, st, ex = start(sc, seed, n)
    cal = run(calibrate(ex))
    return oracle.calibration_errors(truth, cal, *st.hidden["calibration"]), cal


def test_noiseless_calibration_recovers_the_true_beams():
    err, cal = calibrated(scenario(NOISELESS), 30, 64)
    assert np.abs(err["angle_rad"]).max() < 1e-6  # < 1e-3 mrad
    assert np.abs(err["offset_mm"]).max() < TOL
    assert cal.residual_rms.max() < TOL


@pytest.mark.parametrize("lat_us,hyst_um", [(50.0, 0.0), (50.0, 3.0), (0.0, 3.0)])
def test_calibration_bias_is_along_each_normal(lat_us, hyst_um):
    """Each calibration crossing runs along the beam's +normal at pass speed: a
    constant latency and the hysteresis move every midpoint by v * latency + hh
    along that normal, so each fitted line is parallel to the true one (angle
    exact) and offset by exactly that much."""
    sc = with_latency(NOISELESS, lat_us, **{"crossbeam.hysteresis_um": hyst_um})
    err, _ = calibrated(sc, 31, 32)
    offset = sc.motion.pass_speed_mm_s * lat_us * 1e-6 + 0.5 * hyst_um * UM
    assert np.abs(err["angle_rad"]).max() < 1e-6
    np.testing.assert_allclose(err["offset_mm"], offset, rtol=0, atol=TOL)


def test_calibration_latency_compensation_leaves_the_hysteresis():
    """With latency compensation on, a known constant latency is removed from the
    calibration crossings: the lines are offset by the hysteresis alone."""
    sc = with_latency(NOISELESS, 50.0, **{"crossbeam.hysteresis_um": 3.0, "strategy.latency_compensation": True})
    err, _ = calibrated(sc, 31, 32)
    np.testing.assert_allclose(err["offset_mm"], 1.5 * UM, rtol=0, atol=TOL)


def test_calibration_is_exact_under_a_smooth_platen_field():
    """Only the platen field on: the fitted lines are exact in the reported frame.
    Measured through the local map (the true direction of the fitted line at its
    point, by central differences of true_xy) the angle error is < 1e-3 mrad,
    whereas oracle.calibration_errors, which removes only the platen's global
    rotation, also counts the field's local shear (reported, not asserted)."""
    on = {k: v for k, v in NOISELESS.items() if k != "platen.field_amplitude_um"}
    _, truth, st, ex = start(scenario(on), 33, 128)
    cal = run(calibrate(ex))
    module, offset = st.hidden["calibration"]
    d = np.stack([np.cos(cal.angle), np.sin(cal.angle)], -1)
    h = 1e-2
    dt = true_xy(truth, module, cal.point + h * d) - true_xy(truth, module, cal.point - h * d)
    local_err = np.arctan2(dt[..., 1], dt[..., 0]) - truth.beam_angle
    assert np.abs(local_err).max() < 1e-6
    oracle_err = oracle.calibration_errors(truth, cal, module, offset)["angle_rad"]
    print(f"field only: local-frame angle error max {np.abs(local_err).max() / 1e-3:.2e} mrad; "
          f"oracle angle error std {(oracle_err.std(axis=0) / 1e-3).round(4)} mrad")


def test_calibration_spread_with_default_noise():
    """Not a tuned bound: the fit's angle error must be well inside the beams'
    +-1 deg install error it corrects (17 mrad), and its residuals nonzero."""
    err, cal = calibrated(scenario(), 32, 256)
    a = err["angle_rad"] / 1e-3
    print(f"angle error mrad: std {a.std(axis=0).round(4)} max {np.abs(a).max(axis=0).round(4)}; "
          f"offset um: mean {(err['offset_mm'].mean(axis=0) / UM).round(3)} "
          f"std {(err['offset_mm'].std(axis=0) / UM).round(3)}")
    assert np.abs(a).max() < 0.1 * np.radians(1.0) / 1e-3
    assert (cal.residual_rms > 0).all()


# ---- the spiral search -----------------------------------------------------------------------------------
def sniff(sc: Scenario, seed: int, n: int, displacement: np.ndarray | None = None):
    """Sniff from the drawing's hole position (a blind guess), so the spiral searches."""
    sc = validate(apply_overrides(sc.model_dump(exclude={"rows"}), {"fixture.guess": "nominal"}))
    model, truth, st, ex = start(sc, seed, n)
    if displacement is not None:  # a deterministic fixture displacement instead of the drawn one
        truth = dataclasses.replace(truth, holes=model.holes_nom_mm[None] + displacement[:, None, :])
        ex = Executor(model, truth, st, ex.rng)
    run(calibrate(ex))
    setup(ex)
    hole = np.arange(n) % model.n_holes
    est = run(sniff_hole(ex, hole))
    err = np.linalg.norm(est["centre"] - oracle.hole_at(truth, model.sniffer_module, hole, truth.sniffer_offset),
                         axis=-1)
    return est, err


CORNERS = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]] * 8, dtype=float)


@pytest.mark.parametrize("noise", ["noiseless", "defaults"])
@pytest.mark.parametrize("where", ["drawn", "corners"])
def test_spiral_finds_holes_displaced_up_to_10_mm(noise, where):
    sc = scenario(NOISELESS) if noise == "noiseless" else scenario()
    assert sc.fixture.displacement_mm == 10.0
    disp = None if where == "drawn" else CORNERS * sc.fixture.displacement_mm
    est, err = sniff(sc, 40, 32, disp)
    assert est["ok"].all(), int((~est["ok"]).sum())
    if noise == "noiseless":
        assert err.max() < TOL
    print(f"{noise}, {where}: hole error {um_stats(err)}")


def test_spiral_reports_a_hole_out_of_reach():
    """A hole displaced by (14, 14) mm (19.8 mm, beyond the 15 mm search radius
    plus the hole radius) is not found; the estimate says so."""
    sc = scenario(NOISELESS)
    disp = np.tile([[14.0, 14.0], [0.0, 0.0]], (8, 1))
    est, err = sniff(sc, 41, 16, disp)
    np.testing.assert_array_equal(est["ok"], np.tile([False, True], 8))
    assert err[1::2].max() < TOL


@pytest.mark.parametrize("hyst_um", [0.0, 4.0])
def test_a_noiseless_sniffer_at_rest_reads_the_truth_after_the_spiral(hyst_um):
    """Every noise term zero: once the spiral has stopped on a HOLE reading and
    braked, the spot reads HOLE exactly when it truly is within r_eff of a hole
    axis (the sensor has no noise and, with zero hysteresis, no memory)."""
    sc = scenario(NOISELESS, **{"sniffer.hysteresis_um": hyst_um})
    model, truth, st, ex = start(sc, 42, 128)
    run(calibrate(ex))
    setup(ex)
    hole = np.arange(128) % model.n_holes
    c_s = st.estimates["sniffer"]
    centre = np.stack([c_s["x"], c_s["y"]], -1) + (model.holes_nom_mm[hole] - model.crossing_nom_mm)
    module = model.sniffer_module
    run(rise(ex, module, "sniffer_travel"))
    ex.move(module, xy=centre)
    ex.move(module, z=sc.fixture.plate_top_mm + sc.sniffer.standoff_mm)
    spiral(ex, module, centre, spiral_vertices(sc.strategy.spiral_pitch_mm, sc.strategy.spiral_max_radius_mm,
                                               sc.strategy.spiral_step_mm), "sniffing")
    p = true_xy(truth, module, st.r[:, module, :2]) + st.eps[:, module] + truth.sniffer_offset
    d = np.linalg.norm(p[:, None] - truth.holes, axis=-1).min(axis=1)
    truly_in = d < model.hole_r_eff_mm - model.sniff_half_hyst_mm  # inside the leave level by the brake distance
    assert np.abs(d - model.hole_r_eff_mm).min() > 1e-6  # no trial is at a tie
    reads_hole = st.sniff >= 0
    wrong = np.flatnonzero(reads_hole != truly_in)
    assert wrong.size == 0, (f"{wrong.size} of 128 trials read {'HOLE' if reads_hole[wrong[0]] else 'SURFACE'} "
                             f"{(model.hole_r_eff_mm - d[wrong[0]]) / UM:.2f} um inside the edge")


# ---- determinism -------------------------------------------------------------------------------------------
def test_same_seed_same_trials_different_seed_different_trials():
    sc = scenario()
    a = trial_batch(sc, np.random.default_rng(77), 48)
    b = trial_batch(sc, np.random.default_rng(77), 48)
    c = trial_batch(sc, np.random.default_rng(78), 48)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for k in ("sniffer", "hole", "peg", "insertion", "t_total"):
        assert not np.array_equal(a[k], c[k]), k
