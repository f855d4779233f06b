"""The hidden truth (twin.truth): the platen map from a module's reported position
to where its axis truly is, its inverse, the drawn cell, and the controller's
initial guesses built from it (twin.guesses). Units: mm."""

from __future__ import annotations

import numpy as np
import pytest

from twin.guesses import draw_guesses, true_crossing
from twin.model import GRIPPER, SNIFFER, compile_model
from twin.scenario import Scenario, apply_overrides, validate
from twin.truepath import FIELD_TOL_MM, path_args, path_at
from twin.truth import beam_normals, draw, platen_linear, reported_for_true, true_xy

B = 64
PLATEN_OFF = {"platen.rotation_mrad": 0.0, "platen.scale_ppm": 0.0, "platen.field_amplitude_um": 0.0}
MODULE_OFF = {"modules.tooth_amplitude_um": 0.0, "modules.scale_ppm": 0.0}


def scenario(**over) -> Scenario:
    return validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), over))


def cell(seed: int = 1, n: int = B, **over):
    model = compile_model(scenario(**over))
    return model, draw(model, np.random.default_rng(seed), n)


def points(rng, n: int, *extra: int) -> np.ndarray:
    """Random reported positions over the platen's interior, (n, *extra, 2)."""
    return rng.uniform([80.0, 80.0], [720.0, 1220.0], (n, *extra, 2))


# ---- the platen map -------------------------------------------------------------------------
@pytest.mark.parametrize("module", [GRIPPER, SNIFFER])
def test_reported_for_true_inverts_true_xy(module):
    """Every error term on at its default: the oracle's inverse lands on the
    requested true point to < 1e-9 mm, and maps a true position back to its r."""
    _, truth = cell(2, 256)
    rng = np.random.default_rng(3)
    p = points(rng, 256)
    off = rng.uniform(-1.0, 1.0, (256, 2))
    r = reported_for_true(truth, module, p, off)
    assert np.abs(true_xy(truth, module, r) + off - p).max() < 1e-9
    r0 = points(rng, 256)
    back = reported_for_true(truth, module, true_xy(truth, module, r0) + off, off)
    assert np.abs(back - r0).max() < 1e-9
    assert np.abs(r - (p - off)).max() > 1e-3  # not the identity: the start offsets alone are +-5 mm


def test_without_error_terms_the_map_is_the_start_offset():
    _, truth = cell(4, **PLATEN_OFF, **MODULE_OFF)
    r = points(np.random.default_rng(5), B, 7)
    for module in (GRIPPER, SNIFFER):
        np.testing.assert_allclose(true_xy(truth, module, r), r + truth.b[:, None, module], rtol=0, atol=1e-12)


def test_extra_axes_between_batch_and_xy_are_per_trial():
    """r (B, K, 2) maps each of the K points with its own trial's platen."""
    _, truth = cell(6)
    r = points(np.random.default_rng(7), B, 5)
    many = true_xy(truth, SNIFFER, r)
    for k in range(5):
        np.testing.assert_allclose(many[:, k], true_xy(truth, SNIFFER, r[:, k]), rtol=0, atol=1e-12)


def test_linear_part_is_rotation_and_scale_of_scaled_and_offset_r():
    """Field and tooth off: p = (1 + s_G) R(phi_G) ((1 + s_i) r + b_i), at 100x the
    default scale errors so that a wrong sign or axis would show."""
    _, truth = cell(8, **{"platen.field_amplitude_um": 0.0, "modules.tooth_amplitude_um": 0.0,
                          "platen.scale_ppm": 3000.0, "modules.scale_ppm": 200.0})
    r = points(np.random.default_rng(9), B)
    for module in (GRIPPER, SNIFFER):
        q = (1 + truth.mod_scale[:, module]) * r + truth.b[:, module]
        c, s = np.cos(truth.phi), np.sin(truth.phi)
        expect = (1 + truth.scale)[:, None] * np.stack([c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1]], -1)
        np.testing.assert_allclose(true_xy(truth, module, r), expect, rtol=0, atol=1e-10)


def test_the_platen_field_is_shared_by_both_modules():
    """Without the modules' own errors (tooth, scale), both modules standing on the
    same platen point q = r + b_i are at the same true position."""
    _, truth = cell(10, **MODULE_OFF)
    r = points(np.random.default_rng(11), B)
    a = true_xy(truth, GRIPPER, r)
    b = true_xy(truth, SNIFFER, r + truth.b[:, GRIPPER] - truth.b[:, SNIFFER])
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
    # and the field is not zero: it bends the map away from its linear part
    _, flat = cell(10, **MODULE_OFF, **{"platen.field_amplitude_um": 0.0})
    assert np.abs(true_xy(flat, GRIPPER, r) - a).max() > 1e-3


def test_tooth_error_is_periodic_with_the_pitch_on_each_own_axis():
    """Field off: stepping r by one tooth pitch moves the module by the linear
    part's step exactly; within a pitch the tooth error is a sinusoid of amplitude
    a on that axis alone, with its own phase per module."""
    sc = scenario(**{"platen.field_amplitude_um": 0.0})
    model = compile_model(sc)
    truth = draw(model, np.random.default_rng(12), B)
    pitch, amp = sc.modules.tooth_pitch_mm, sc.modules.tooth_amplitude_um * 1e-3
    r = points(np.random.default_rng(13), B)
    for module in (GRIPPER, SNIFFER):
        g = (1 + truth.scale)[:, None, None] * np.stack(
            [np.stack([np.cos(truth.phi), -np.sin(truth.phi)], -1),
             np.stack([np.sin(truth.phi), np.cos(truth.phi)], -1)], -2)
        for axis in (0, 1):
            d = np.zeros(2)
            d[axis] = pitch
            step = np.einsum("bij,bj->bi", g, (1 + truth.mod_scale[:, module]) * d)
            got = true_xy(truth, module, r + d) - true_xy(truth, module, r)
            np.testing.assert_allclose(got, step, rtol=0, atol=1e-11)
    # the tooth term alone: sample one pitch along x
    _, only = cell(14, **PLATEN_OFF, **{"modules.scale_ppm": 0.0})
    u = np.linspace(0.0, pitch, 401)
    r = np.stack([400.0 + u, np.full_like(u, 650.0)], -1)[None].repeat(B, 0)
    err = {m: true_xy(only, m, r) - r - only.b[:, None, m] for m in (GRIPPER, SNIFFER)}
    for m in (GRIPPER, SNIFFER):
        np.testing.assert_allclose(err[m][..., 0].max(axis=1), amp, rtol=1e-4)
        np.testing.assert_allclose(err[m][..., 0].min(axis=1), -amp, rtol=1e-4)
        np.testing.assert_allclose(np.ptp(err[m][..., 1], axis=1), 0.0, atol=1e-15)  # y does not follow x
    assert np.abs(err[GRIPPER][..., 0] - err[SNIFFER][..., 0]).max() > amp  # phases differ


@pytest.mark.parametrize("module", [GRIPPER, SNIFFER])
def test_true_path_is_true_xy_along_its_lines(module):
    """The refinements' path (twin.truepath's kernels): along each point's own reported line,
    near its anchor and far beyond the field's linear reach (evaluated afresh there),
    it is true_xy to its stated tolerance (1e-9 mm, a millionth of the 0.001 um the
    sensors promise), at the anchor to rounding; its slope is true_xy's."""
    _, truth = cell(21, 16, **{"platen.field_amplitude_um": 60.0})  # 4x the default field: a harder test
    rng = np.random.default_rng(22)
    n = 400
    rows = rng.integers(0, 16, n)
    r0 = points(rng, n)
    a = rng.uniform(0, 2 * np.pi, n)
    u = np.stack([np.cos(a), np.sin(a)], axis=-1)
    s0 = rng.uniform(0, 40, n)

    def exact(s):
        full = np.broadcast_to((r0 + u * s[:, None])[None], (16, n, 2))
        return true_xy(truth, module, np.ascontiguousarray(full))[rows, np.arange(n)]

    args = path_args(truth, module)
    assert args[-1] < 0.02  # the field's linear reach: a strong field, 20 um of travel already calls for a fresh anchor
    for ds in (0.0, 3e-3, -8e-3, 0.05, 2.0):
        s = s0 + ds * rng.uniform(0.5, 1.0, n)
        p, dp = path_at(*args, rows, r0, u, s0, s)
        np.testing.assert_allclose(p, exact(s), rtol=0, atol=1e-12 if ds == 0 else FIELD_TOL_MM)
        h = 1e-4
        np.testing.assert_allclose(dp, (exact(s + h) - exact(s - h)) / (2 * h), rtol=0, atol=1e-6)


# ---- the drawn cell -----------------------------------------------------------------------------
def test_drawn_cell_within_its_stated_ranges():
    sc = scenario()
    model, truth = cell(17, 512)
    cb = sc.crossbeam
    dang = truth.beam_angle - model.beam_angle_nom_rad
    assert np.abs(dang).max() <= np.radians(cb.install_angle_deg) and np.abs(dang).max() > 0.9 * np.radians(1.0)
    # a beam is moved off its nominal point along its own normal only, by up to the install offset
    d = truth.beam_point - model.beam_point_nom_mm
    t = np.stack([np.cos(truth.beam_angle), np.sin(truth.beam_angle)], -1)
    np.testing.assert_allclose(np.sum(d * t, axis=-1), 0.0, atol=1e-12)
    assert np.linalg.norm(d, axis=-1).max() <= cb.install_offset_mm + 1e-12
    # the fixture is one rigid plate: every hole moves by the same displacement
    disp = truth.holes - model.holes_nom_mm
    np.testing.assert_allclose(disp, disp[:, :1].repeat(model.n_holes, 1), rtol=0, atol=1e-12)
    assert np.abs(disp).max() <= sc.fixture.displacement_mm
    assert abs(np.corrcoef(disp[:, 0, 0], disp[:, 0, 1])[0, 1]) < 0.15  # x and y drawn apart
    assert np.abs(truth.bin_pick - model.bin_pick_nom_mm).max() <= sc.bin.displacement_mm
    assert np.abs(truth.b).max() <= sc.modules.start_offset_mm
    assert np.abs(truth.sniffer_offset).max() <= sc.sniffer.tip_offset_mm
    _, fig3 = cell(17, 512, **{"sniffer.mount": "gripper"})
    assert np.abs(fig3.sniffer_offset - sc.sniffer.gripper_offset_mm).max() <= sc.sniffer.tip_offset_mm


# ---- the crossing and the guesses ------------------------------------------------------------------
def test_true_crossing_lies_on_both_true_diagonals():
    model, truth = cell(18, 256)
    c = true_crossing(truth)
    for j in (1, 2):
        n = np.stack([-np.sin(truth.beam_angle[:, j]), np.cos(truth.beam_angle[:, j])], -1)
        np.testing.assert_allclose(np.sum(n * (c - truth.beam_point[:, j]), axis=-1), 0.0, atol=1e-10)
    assert np.abs(c - model.crossing_nom_mm).max() > 0.1  # the install errors move it
    _, exact = cell(18, 8, **{"crossbeam.install_angle_deg": 0.0, "crossbeam.install_offset_mm": 0.0})
    np.testing.assert_allclose(true_crossing(exact), np.broadcast_to(model.crossing_nom_mm, (8, 2)), atol=1e-12)


def test_rough_guesses_are_the_truth_from_the_true_crossing_within_the_error():
    model, truth = cell(19, 512, **{"bin.guess_error_mm": 3.0})
    holes, pick = draw_guesses(model, truth, np.random.default_rng(20))
    c = true_crossing(truth)
    err_h = holes - (truth.holes - c[:, None])
    err_p = pick - (truth.bin_pick - c)
    assert np.abs(err_h).max() <= 2.0 and np.abs(err_h).max() > 1.9
    assert np.abs(err_p).max() <= 3.0 and np.abs(err_p).max() > 2.9
    assert abs(err_h.mean()) < 0.1 and abs(err_p.mean()) < 0.2
    assert np.abs(np.diff(err_h, axis=1)).max() > 0.1  # each hole's guess errs on its own
    model, truth = cell(19, 16, **{"fixture.guess_error_mm": 0.0, "bin.guess_error_mm": 0.0})
    holes, pick = draw_guesses(model, truth, np.random.default_rng(20))
    np.testing.assert_allclose(holes, truth.holes - true_crossing(truth)[:, None], atol=1e-12)
    np.testing.assert_allclose(pick, truth.bin_pick - true_crossing(truth), atol=1e-12)


@pytest.mark.parametrize("which", ["fixture", "bin"])
def test_nominal_guess_is_the_drawing_from_the_drawings_crossing(which):
    model, truth = cell(21, 16, **{f"{which}.guess": "nominal"})
    holes, pick = draw_guesses(model, truth, np.random.default_rng(22))
    drawn_h = np.broadcast_to(model.holes_nom_mm - model.crossing_nom_mm, holes.shape)
    drawn_p = np.broadcast_to(model.bin_pick_nom_mm - model.crossing_nom_mm, pick.shape)
    if which == "fixture":
        np.testing.assert_array_equal(holes, drawn_h)
        assert np.abs(pick - drawn_p).max() > 1.0  # the bin's guess stays rough
    else:
        np.testing.assert_array_equal(pick, drawn_p)
        assert np.abs(holes - drawn_h).max() > 1.0
    guess = holes if which == "fixture" else pick
    guess[0] += 1.0  # writable and each trial's own, not a broadcast view of the drawing
    np.testing.assert_array_equal(guess[1:], (drawn_h if which == "fixture" else drawn_p)[1:])


def test_derived_values_follow_a_truth_changed_in_place():
    """The beam normals and the platen's linear part are computed once per truth and
    reused; a source changed in place (a knocked beam) gives fresh ones, never stale."""
    _, truth = cell(3, 8)
    n = beam_normals(truth)
    assert beam_normals(truth) is n
    np.testing.assert_array_equal(n, np.stack([-np.sin(truth.beam_angle), np.cos(truth.beam_angle)], axis=-1))
    truth.beam_angle[:, 1] += 2e-3  # what faults.knock_beam does
    knocked = beam_normals(truth)
    assert knocked is not n
    np.testing.assert_array_equal(knocked[:, 1], np.stack([-np.sin(truth.beam_angle[:, 1]),
                                                           np.cos(truth.beam_angle[:, 1])], axis=-1))
    gc, gs = platen_linear(truth)
    np.testing.assert_array_equal(gc, (1.0 + truth.scale) * np.cos(truth.phi))
    truth.phi[:] += 1e-3
    np.testing.assert_array_equal(platen_linear(truth)[1], (1.0 + truth.scale) * np.sin(truth.phi))
