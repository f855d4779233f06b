"""Localizing a held prism from one pass (twin.prism_fit.prism_lsq): exact when
every error term and noise is off, and, with the default cell, an angle error
of the size its own covariance predicts. Units: mm, rad."""

from __future__ import annotations

import numpy as np
import pytest

from tests.twin.test_prism import KEYED, prism_cell
from twin import oracle
from twin.calibration import calibrate, switch_sigma
from twin.executor import Executor
from twin.model import GRIPPER
from twin.prism_fit import prism_lsq
from twin.state import HELD_PEG, TOOL_HELD, part_angle
from twin.strategy import _full, pass_z, pass_zone, run

EXACT = {"crossbeam.edge_noise_um": 0.0, "modules.pass_jitter_um": 0.0, "modules.repeatability_um": 0.0,
         "crossbeam.latency_min_us": 0.0, "crossbeam.latency_max_us": 0.0, "crossbeam.hysteresis_um": 0.0,
         "modules.tooth_amplitude_um": 0.0, "platen.field_amplitude_um": 0.0, "platen.scale_ppm": 0.0,
         "modules.scale_ppm": 0.0}


def one_pass(n, seed, vertices=None, passes=1, prior_sd=None, **over):
    """A calibrated cell whose gripper holds a prism (grasp offset and turn drawn),
    after `passes` +y passes: (estimate of the last, true module position at C, true
    angle in the frame); with passes = 2, a list of both estimates first. `prior_sd`:
    the fit knows the true angle to that (rad), as after a commanded turn."""
    model, truth, st, rng = prism_cell(n, seed, vertices, **over)
    ex = Executor(model, truth, st, rng, per_trial=True)
    cal = run(calibrate(ex))
    st.held[:], st.gripped[:] = HELD_PEG, HELD_PEG
    st.grasp = rng.uniform(-0.2, 0.2, (n, 2))
    st.grasp_rot = rng.uniform(-1, 1, n) * np.radians(model.scenario.peg.grasp_rotation_deg)
    x, y0, y1 = pass_zone(ex, TOOL_HELD)
    vp = model.scenario.motion.pass_speed_mm_s
    ests = []
    for _ in range(passes):
        ex.move(GRIPPER, xy=_full(ex, [x, y0 - 40.0]))
        ex.move(GRIPPER, z=pass_z(ex, TOOL_HELD))
        ex.move(GRIPPER, xy=_full(ex, [x, y0]), v1=vp)
        lat = ex.move(GRIPPER, xy=_full(ex, [x, y1]), speed=vp, v0=vp, v1=vp).beams[TOOL_HELD]
        assert lat.valid.all()
        if prior_sd is None:
            phi0, window = st.theta[:, 0], np.radians(10.0)
        else:  # (its own random stream: the cell's draws are the same either way)
            phi0 = part_angle(truth, st) - truth.phi + np.random.default_rng(99).normal(0, prior_sd, n)
            window = 6 * prior_sd
        ests.append(prism_lsq(lat.r_latch, cal, model.peg_poly_mm, np.full(3, switch_sigma(ex, vp)),
                              phi0, window, prior_sd=prior_sd))
        ex.move(GRIPPER, z=80.0)
    c_true = oracle.at_c(truth, GRIPPER, oracle.c_origin_world(truth, cal, *st.hidden["calibration"]), st.grasp)
    if passes == 2:
        return ests, c_true, part_angle(truth, st) - truth.phi
    return ests[0], c_true, part_angle(truth, st) - truth.phi


@pytest.mark.parametrize("vertices", [None, KEYED], ids=["square", "keyed"])
def test_exact_without_errors_or_noise(vertices):
    est, c_true, phi_true = one_pass(200, 3, vertices, **EXACT)
    np.testing.assert_allclose(np.stack([est["x"], est["y"]], -1), c_true, atol=1e-7)
    np.testing.assert_allclose(est["phi"], phi_true, atol=1e-7)
    assert est["residual_rms"].max() < 1e-7


@pytest.mark.parametrize("vertices", [None, KEYED], ids=["square", "keyed"])
def test_the_angle_repeats_as_its_covariance_says(vertices):
    """Two passes of the same grasp (the calibration's own error, common to both and
    not in this fit's covariance, cancels; so does the tooth error, which repeats at
    the same reported positions): over 2000 pairs their angles differ by what the two
    fits' sigmas predict, to 25% in rms. A fit whose angle a second branch matches
    about as well says so (`ambiguous`: the keyed shape near square to the beams, a
    square never); no pair of unflagged fits lands on different branches."""
    (first, second), _, _ = one_pass(2000, 4, vertices, passes=2)
    clear = ~(first["ambiguous"] | second["ambiguous"])
    diff = (second["phi"] - first["phi"])[clear]
    sd = np.hypot(first["phi_sd"], second["phi_sd"])[clear]
    ratio = np.sqrt(np.mean(diff**2)) / np.sqrt(np.mean(sd**2))
    print(f"pass-to-pass angle rms {np.sqrt(np.mean(diff**2)) * 1e3:.3f} mrad, observed/predicted {ratio:.2f}, "
          f"ambiguous {np.mean(~clear):.2%}")
    assert 0.8 < ratio < 1.25
    assert np.max(np.abs(diff) / sd) < 6.0
    # a part nearly square to a beam (the square at 0 deg to M) fits turned either way: a real
    # ambiguity of the layout, flagged, for a few percent of random grasps
    assert np.mean(clear) > (0.95 if vertices is None else 0.85)


def test_a_known_turn_tells_the_mirror_solutions_apart():
    """The square turned square to beam M (within a few mrad: the hole's angle),
    as the strategy turns it before its pass: without the commanded angle as a prior
    the width cannot tell +delta from -delta; with it (1 mrad) no fit lands on the
    wrong one unflagged but 1 in 1000 (2% without), fewer are left in doubt, and the
    angle is right to its sigma."""
    over = {"peg.grasp_rotation_deg": 0.3, "modules.tooth_amplitude_um": 0.0}
    est0, _, phi_true = one_pass(1000, 6, **over)
    wrong0 = np.abs(est0["phi"] - phi_true) > 6 * est0["phi_sd"]
    print(f"without the prior: {np.mean(est0['ambiguous']):.1%} ambiguous, {np.mean(wrong0):.1%} on the wrong branch")
    assert np.mean(est0["ambiguous"] | wrong0) > 0.03
    est, _, _ = one_pass(1000, 6, prior_sd=1e-3, **over)  # the same passes, the angle known to 1 mrad
    err = (est["phi"] - phi_true) / est["phi_sd"]
    print(f"with it: {np.mean(est['ambiguous']):.1%} ambiguous, rms {np.sqrt(np.mean(err**2)):.2f} sigma")
    assert np.mean(np.abs(err[~est["ambiguous"]]) > 6) < 0.005  # against 2% without
    assert np.mean(est["ambiguous"]) < np.mean(est0["ambiguous"]) / 2
    assert np.sqrt(np.mean(err**2)) < 1.3
