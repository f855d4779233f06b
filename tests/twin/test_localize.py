"""The paper's localization equations (twin.localize) on synthetic, exact readings.

Readings are constructed analytically from a known geometry (no simulator):
a cylinder of radius rho whose axis sits at `o` from the module axis, moving
along +y at reported x = x_pass, switches beam j (through q_j at angle theta_j,
normal n_j = (-sin, cos)) where the signed distance n_j . (c - q_j) = -+ rho:

    y_break/make = q_jy - o_y + tan(theta_j) (x_pass + o_x - q_jx) -+ rho / cos(theta_j)

The true answer is the reported module position at which the object is at the
N/P crossing C: (C_x - o_x, C_y - o_y). Units: mm, rad.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twin.localize import BeamCalibration, M, N, P, cylinder_from_pass, fit_line, hole_from_edges


def line_points(theta, point, t):
    """Points point + t (cos, sin) along a line, (B, K, 2)."""
    d = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    return point[:, None, :] + t[..., None] * d[:, None, :]


def crossing_of(theta_a, pa, theta_b, pb):
    """Intersection of two lines by solving the 2x2 system pa + s da = pb + t db."""
    out = []
    for ta, a, tb, b in zip(theta_a, pa, theta_b, pb):
        A = np.array([[np.cos(ta), -np.cos(tb)], [np.sin(ta), -np.sin(tb)]])
        s, _ = np.linalg.solve(A, b - a)
        out.append(a + s * np.array([np.cos(ta), np.sin(ta)]))
    return np.array(out)


def synth_pass(theta, q, rho, off, x_pass):
    """Exact latched y (B, 3, 2) of a +y pass, from the formula in the module docstring."""
    cx = x_pass + off[:, 0]
    centre_y = q[..., 1] + np.tan(theta) * (cx[:, None] - q[..., 0]) - off[:, 1:2]
    half = rho[:, None] / np.cos(theta)
    return np.stack([centre_y - half, centre_y + half], axis=-1)


# ---- fit_line ------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-500, 500), st.floats(-500, 500), st.integers(2, 12))
def test_fit_line_recovers_a_known_line(theta, px, py, k):
    t = np.linspace(-7.0, 9.0, k)[None]
    pts = line_points(np.array([theta]), np.array([[px, py]]), t)
    ang, c, rms = fit_line(pts)
    assert ang[0] == pytest.approx(theta, abs=1e-9)
    # the centroid lies on the line, at the mean of the parameters
    np.testing.assert_allclose(c[0], [px, py] + t.mean() * np.array([np.cos(theta), np.sin(theta)]), atol=1e-9)
    assert rms[0] < 1e-9


def test_fit_line_residual_and_angle_range():
    """Perpendicular residuals of +-e (balanced, so the line stays put) give rms e;
    a line given in the opposite direction gives the same angle in (-pi/2, pi/2]."""
    theta = np.array([0.7, -0.6])
    p = np.array([[400.0, 662.0], [10.0, -3.0]])
    t = np.array([[-5.0, -5.0, 5.0, 5.0], [-3.0, -3.0, 3.0, 3.0]])
    pts = line_points(theta, p, t)
    n = np.stack([-np.sin(theta), np.cos(theta)], -1)
    e = 2e-3
    pts = pts + (np.array([1, -1, 1, -1]) * e)[None, :, None] * n[:, None, :]
    ang, c, rms = fit_line(pts)
    np.testing.assert_allclose(ang, theta, atol=1e-12)
    np.testing.assert_allclose(c, p, atol=1e-12)
    np.testing.assert_allclose(rms, e, rtol=1e-9)
    ang2, _, _ = fit_line(pts[:, ::-1])
    np.testing.assert_allclose(ang2, theta, atol=1e-12)
    ang3, _, _ = fit_line(line_points(theta + np.pi, p, t))
    np.testing.assert_allclose(ang3, theta, atol=1e-9)


def test_fit_line_batch_rows_independent():
    rng = np.random.default_rng(1)
    theta = rng.uniform(-1, 1, 5)
    p = rng.uniform(0, 800, (5, 2))
    t = np.sort(rng.uniform(-10, 10, (5, 6)), axis=1)
    pts = line_points(theta, p, t) + rng.normal(0, 1e-3, (5, 6, 2))
    ang, c, rms = fit_line(pts)
    for i in range(5):
        a1, c1, r1 = fit_line(pts[i:i + 1])
        assert a1[0] == pytest.approx(ang[i], abs=1e-15)
        np.testing.assert_allclose(c1[0], c[i], atol=1e-12)
        assert r1[0] == pytest.approx(rms[i], abs=1e-15)


# ---- BeamCalibration -----------------------------------------------------------------
def calib(theta, points):
    return BeamCalibration(np.asarray(theta, float), np.asarray(points, float), np.zeros(np.shape(theta)))


def test_crossing_and_m_offset_from_synthetic_lines():
    theta = np.array([[0.012, np.radians(40.3), np.radians(-34.2)],
                      [-0.01, np.radians(39.1), np.radians(-35.9)]])
    cross = np.array([[400.2, 661.7], [396.0, 665.0]])
    dm = np.array([-12.3, -11.5])  # M's y below C at C's x
    pts = np.zeros((2, 3, 2))
    along = np.array([7.0, -3.0, 11.0])  # each line's stored point anywhere on it
    for j in (N, P):
        pts[:, j] = cross + along[j] * np.stack([np.cos(theta[:, j]), np.sin(theta[:, j])], -1)
    m_at_c = cross + np.stack([np.zeros(2), dm], -1)
    pts[:, M] = m_at_c + along[M] * np.stack([np.cos(theta[:, M]), np.sin(theta[:, M])], -1)
    cal = calib(theta, pts)
    np.testing.assert_allclose(cal.crossing, cross, atol=1e-10)
    np.testing.assert_allclose(cal.crossing, crossing_of(theta[:, N], pts[:, N], theta[:, P], pts[:, P]), atol=1e-10)
    np.testing.assert_allclose(cal.m_offset, dm, atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.05, 0.05), st.floats(0.3, 1.1), st.floats(-1.1, -0.3), st.floats(-20, 20), st.floats(-20, 20))
def test_crossing_does_not_depend_on_the_stored_point(tm, tn, tp, sn, sp):
    theta = np.array([[tm, tn, tp]])
    cross = np.array([[400.0, 662.0]])
    pts = np.zeros((1, 3, 2))
    pts[:, N] = cross + sn * np.array([np.cos(tn), np.sin(tn)])
    pts[:, P] = cross + sp * np.array([np.cos(tp), np.sin(tp)])
    pts[:, M] = [[380.0, 650.0]]
    cal = calib(theta, pts)
    np.testing.assert_allclose(cal.crossing, cross, atol=1e-9)
    assert cal.m_offset[0] == pytest.approx(650.0 + np.tan(tm) * 20.0 - 662.0, abs=1e-9)


# ---- Algorithm 1: cylinder_from_pass -------------------------------------------------------
def geometry(b, rng):
    theta = np.stack([rng.uniform(-0.03, 0.03, b), np.radians(40) + rng.uniform(-0.02, 0.02, b),
                      np.radians(-35) + rng.uniform(-0.02, 0.02, b)], -1)
    q = np.stack([np.stack([rng.uniform(380, 420, b), 650 + rng.uniform(-0.5, 0.5, b)], -1),
                  np.stack([400 + rng.uniform(-0.5, 0.5, b), 662 + rng.uniform(-0.5, 0.5, b)], -1)], 1)
    q = np.concatenate([q[:, :1], q[:, 1:2], q[:, 1:2]], axis=1)  # N and P through one crossing
    q[:, 2] += 3.0 * np.stack([np.cos(theta[:, 2]), np.sin(theta[:, 2])], -1)  # P's point elsewhere on P
    return theta, q


def test_cylinder_from_pass_exact():
    rng = np.random.default_rng(11)
    b = 64
    theta, q = geometry(b, rng)
    rho = rng.uniform(1.0, 3.5, b)
    off = rng.uniform(-1, 1, (b, 2))
    x_pass = 400 + rng.uniform(-10, 10, b)
    y = synth_pass(theta, q, rho, off, x_pass)
    cal = calib(theta, q)
    cross = crossing_of(theta[:, N], q[:, N], theta[:, P], q[:, P])
    est = cylinder_from_pass(y, x_pass, cal)
    np.testing.assert_allclose(est["x"], cross[:, 0] - off[:, 0], atol=1e-9)
    np.testing.assert_allclose(est["y"], cross[:, 1] - off[:, 1], atol=1e-9)
    np.testing.assert_allclose(est["y_from_p"], cross[:, 1] - off[:, 1], atol=1e-9)
    np.testing.assert_allclose(est["diameter"], 2 * rho, atol=1e-9)
    np.testing.assert_allclose(est["diameter_diag"], 2 * rho[:, None] * np.ones(2), atol=1e-9)
    np.testing.assert_allclose(est["k"], x_pass + off[:, 0] - cross[:, 0], atol=1e-9)


def test_m_tilt_is_corrected():
    """A 1 deg tilted M and a pass 1 mm off C in x: using the calibrated angle the
    y from M is exact; treating M as level would be off by tan(1 deg) * 1 mm = 17 um."""
    theta = np.array([[np.radians(1.0), np.radians(40.0), np.radians(-35.0)]])
    q = np.array([[[400.0, 650.0], [400.0, 662.0], [400.0, 662.0]]])
    off = np.zeros((1, 2))
    x_pass = np.array([401.0])
    y = synth_pass(theta, q, np.array([1.5]), off, x_pass)
    est = cylinder_from_pass(y, x_pass, calib(theta, q))
    assert est["y"][0] == pytest.approx(662.0, abs=1e-9)
    assert est["x"][0] == pytest.approx(400.0, abs=1e-9)
    level = calib(np.array([[0.0, theta[0, 1], theta[0, 2]]]), q)
    wrong = cylinder_from_pass(y, x_pass, level)
    assert abs(wrong["y"][0] - 662.0) == pytest.approx(np.tan(np.radians(1.0)) * 1.0, rel=1e-2)


@settings(max_examples=60, deadline=None)
@given(st.floats(-50e-3, 50e-3), st.floats(0.0, 10e-3))
def test_common_bias_moves_only_y(bias, hyst):
    """A bias common to every latched y (latency at one speed) shifts only the
    estimated y, by the same amount; a symmetric widening of every beam's
    break/make pair (hysteresis along the normal: +-h / cos theta) changes only
    the diameters, by 2 h."""
    rng = np.random.default_rng(5)
    b = 8
    theta, q = geometry(b, rng)
    rho = rng.uniform(1.0, 3.5, b)
    off = rng.uniform(-1, 1, (b, 2))
    x_pass = 400 + rng.uniform(-10, 10, b)
    cal = calib(theta, q)
    y = synth_pass(theta, q, rho, off, x_pass)
    base = cylinder_from_pass(y, x_pass, cal)
    shifted = cylinder_from_pass(y + bias, x_pass, cal)
    np.testing.assert_allclose(shifted["x"], base["x"], atol=1e-9)
    np.testing.assert_allclose(shifted["y"], base["y"] + bias, atol=1e-9)
    np.testing.assert_allclose(shifted["diameter"], base["diameter"], atol=1e-9)
    widen = (hyst / np.cos(theta))[..., None] * np.array([-1.0, 1.0])
    wide = cylinder_from_pass(y + widen, x_pass, cal)
    np.testing.assert_allclose(wide["x"], base["x"], atol=1e-9)
    np.testing.assert_allclose(wide["y"], base["y"], atol=1e-9)
    np.testing.assert_allclose(wide["diameter"], base["diameter"] + 2 * hyst, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.floats(-0.05, 0.05), st.floats(0.35, 1.2), st.floats(-1.2, -0.35), st.floats(0.5, 4.0),
       st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-12.0, 12.0))
def test_cylinder_from_pass_property(tm, tn, tp, rho, ox, oy, dx):
    theta = np.array([[tm, tn, tp]])
    q = np.array([[[390.0, 649.0], [401.0, 663.0], [401.0, 663.0]]])
    off = np.array([[ox, oy]])
    x_pass = np.array([401.0 + dx])
    y = synth_pass(theta, q, np.array([rho]), off, x_pass)
    est = cylinder_from_pass(y, x_pass, calib(theta, q))
    assert est["x"][0] == pytest.approx(401.0 - ox, abs=1e-8)
    assert est["y"][0] == pytest.approx(663.0 - oy, abs=1e-8)
    assert est["diameter"][0] == pytest.approx(2 * rho, abs=1e-9)


# ---- Algorithm 2: hole_from_edges -------------------------------------------------------------
def edges(c, R, delta):
    """Fig. 6 edge points of a circle (centre c (B, 2), radius R (B,)), chord along x at
    height c_y + delta: P0 (left end), P1 (right end), P2 (top), P3 (bottom) of the
    vertical line through the chord's midpoint."""
    h = np.sqrt(R**2 - delta**2)
    p0 = np.stack([c[:, 0] - h, c[:, 1] + delta], -1)
    p1 = np.stack([c[:, 0] + h, c[:, 1] + delta], -1)
    p2 = np.stack([c[:, 0], c[:, 1] + R], -1)
    p3 = np.stack([c[:, 0], c[:, 1] - R], -1)
    return p0, p1, p2, p3


@settings(max_examples=100, deadline=None)
@given(st.floats(0, 800), st.floats(0, 1300), st.floats(1.0, 5.0), st.floats(-0.99, 0.99))
def test_hole_from_edges_exact(cx, cy, R, frac):
    c = np.array([[cx, cy]])
    R_ = np.array([R])
    p0, p1, p2, p3 = edges(c, R_, np.array([frac * R]))
    est = hole_from_edges(p0, p1, p2, p3)
    np.testing.assert_allclose(est["centre"], c, atol=1e-9)
    assert est["diameter"][0] == pytest.approx(2 * R, abs=1e-9)
    assert est["chord"][0] == pytest.approx(2 * np.sqrt(R**2 - (frac * R) ** 2), abs=1e-9)


def test_hole_edges_biased_outward_keep_the_centre():
    """Leave events latched late by the same b along each motion (latency at one
    speed, hysteresis) put every edge point b further out: the centre stays, the
    diameter grows by 2 b."""
    rng = np.random.default_rng(2)
    c = rng.uniform(300, 500, (16, 2))
    R = rng.uniform(3.0, 3.3, 16)
    p0, p1, p2, p3 = edges(c, R, rng.uniform(-0.9, 0.9, 16) * R)
    b = 4e-3
    est = hole_from_edges(p0 - [b, 0], p1 + [b, 0], p2 + [0, b], p3 - [0, b])
    np.testing.assert_allclose(est["centre"], c, atol=1e-9)
    np.testing.assert_allclose(est["diameter"], 2 * R + 2 * b, atol=1e-9)
