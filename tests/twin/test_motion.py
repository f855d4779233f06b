"""twin.motion against slow, independent references.

The reference speed profile of a time-optimal trapezoid along a segment of
length L is the lower envelope

    v(s) = min(vmax, sqrt(v0^2 + 2 a s), sqrt(v1^2 + 2 a (L - s)))

(accelerate at a from v0, cruise at vmax, decelerate at a to v1), valid when
the segment is long enough for the speed change (|v1^2 - v0^2| <= 2 a L) and
v0, v1 <= vmax. Time is the quadrature t(s) = integral ds / v(s), evaluated
with the substitution s = sigma^2 (resp. L - s = sigma^2) so that the
1/sqrt singularity of a start (stop) from rest is integrable; nothing in the
reference uses the module's ramp lengths, ramp times or inverse formulas.
Units: mm, s.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twin import motion

XY_V, XY_A = 300.0, 2000.0


def seg1(length, vmax=XY_V, a=XY_A, v0=0.0, v1=0.0, direction=(1.0, 0.0, 0.0), start=(10.0, 20.0, 30.0)):
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    r0 = np.array([start], dtype=float)
    return motion.plan(r0, r0 + length * d[None], vmax, a, v0, v1)


def ref_speed(s, L, vmax, a, v0, v1):
    s = np.asarray(s, dtype=float)
    return np.minimum.reduce([np.full_like(s, vmax), np.sqrt(v0**2 + 2 * a * s),
                              np.sqrt(np.maximum(v1**2 + 2 * a * (L - s), 0.0))])


def ref_time(s_end, L, vmax, a, v0, v1, n=20001):
    """t(s_end) = int_0^s_end ds / v(s), split at L/2: the first half with s = q^2,
    the second with L - s = q^2, so that dt = 2 q dq / v stays finite at a rest
    start or stop (there v ~ sqrt(2 a) q). Composite Simpson on each half."""

    def simpson(f, lo, hi):
        if hi <= lo:
            return 0.0
        x = np.linspace(lo, hi, n)
        y = f(x)
        h = (hi - lo) / (n - 1)
        return h / 3 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum())

    def integrand(q, s_of_q, v_end):
        v = ref_speed(s_of_q(q), L, vmax, a, v0, v1)
        with np.errstate(divide="ignore", invalid="ignore"):
            y = 2 * q / v
        limit = 0.0 if v_end > 0 else 2 / np.sqrt(2 * a)  # q -> 0
        return np.where(q == 0, limit, y)

    half = 0.5 * L
    t = simpson(lambda q: integrand(q, lambda x: x * x, v0), 0.0, np.sqrt(min(s_end, half)))
    if s_end > half:
        t += simpson(lambda q: integrand(q, lambda x: L - x * x, v1), np.sqrt(max(L - s_end, 0.0)), np.sqrt(half))
    return t


# ---- plan against the reference -------------------------------------------------------
CASES = [
    # (L, vmax, a, v0, v1): trapezoid from rest, triangle, entry/exit speeds, pass at constant speed
    (200.0, 300.0, 2000.0, 0.0, 0.0),
    (30.0, 300.0, 2000.0, 0.0, 0.0),  # triangle: 2 a L/2 = 60000 < vmax^2
    (10.0, 50.0, 500.0, 0.0, 0.0),  # a z move
    (80.0, 100.0, 2000.0, 100.0, 100.0),  # the cross-beam pass
    (60.0, 300.0, 2000.0, 0.0, 100.0),  # approach that enters the pass at speed
    (60.0, 300.0, 2000.0, 100.0, 0.0),  # leaves the pass and stops
    (5.0, 300.0, 2000.0, 100.0, 40.0),  # short, decelerating triangle-free profile
    (3.0, 300.0, 2000.0, 60.0, 90.0),  # short triangle with nonzero ends
]


@pytest.mark.parametrize("L,vmax,a,v0,v1", CASES)
def test_speed_profile_matches_reference_envelope(L, vmax, a, v0, v1):
    seg = seg1(L, vmax, a, v0, v1)
    s = np.linspace(0.0, L, 2001)[None]
    np.testing.assert_allclose(motion.speed_at_s(seg, s)[0], ref_speed(s[0], L, vmax, a, v0, v1),
                               rtol=0, atol=1e-9 * vmax)


@pytest.mark.parametrize("L,vmax,a,v0,v1", CASES)
def test_time_matches_quadrature(L, vmax, a, v0, v1):
    seg = seg1(L, vmax, a, v0, v1)
    s_pts = np.array([0.0, 0.1, 0.37, 0.5, 0.81, 1.0]) * L
    t = motion.t_at(seg, s_pts[None])[0]
    ref = np.array([ref_time(x, L, vmax, a, v0, v1) for x in s_pts])
    np.testing.assert_allclose(t, ref, rtol=0, atol=1e-7)
    assert seg.duration[0] == pytest.approx(ref_time(L, L, vmax, a, v0, v1), abs=1e-7)


def test_trapezoid_closed_form_numbers():
    """A 200 mm xy move from rest: ramps of vmax^2/2a = 22.5 mm each, 0.15 s each,
    then 155 mm at 300 mm/s: 0.15 + 0.51667 + 0.15 s."""
    seg = seg1(200.0)
    assert seg.s1[0] == pytest.approx(22.5)
    assert seg.s2[0] == pytest.approx(177.5)
    assert seg.vp[0] == pytest.approx(300.0)
    assert seg.duration[0] == pytest.approx(0.3 + 155.0 / 300.0)


def test_triangle_peak_and_duration():
    """30 mm from rest to rest with a = 2000: peak sqrt(a L) = 244.9 mm/s < 300,
    duration 2 sqrt(L / a)."""
    seg = seg1(30.0)
    assert seg.vp[0] == pytest.approx(np.sqrt(2000.0 * 30.0))
    assert seg.s1[0] == pytest.approx(15.0) and seg.s2[0] == pytest.approx(15.0)
    assert seg.duration[0] == pytest.approx(2 * np.sqrt(30.0 / 2000.0))


def test_s_at_integrates_speed():
    """s(t) equals the time integral of the speed along the profile (trapezoid rule
    on a fine grid): s_at and speed_at_s agree with each other at every instant."""
    for L, vmax, a, v0, v1 in CASES:
        seg = seg1(L, vmax, a, v0, v1)
        t = np.linspace(0.0, seg.duration[0], 200001)
        s = motion.s_at(seg, t[None])[0]
        v = motion.speed_at_s(seg, s[None])[0]
        integ = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
        np.testing.assert_allclose(s, integ, rtol=0, atol=2e-6 * L + 1e-9)
        assert s[-1] == pytest.approx(L, abs=1e-9)


@pytest.mark.parametrize("L,vmax,a,v0,v1", CASES)
def test_continuity_at_ramp_boundaries(L, vmax, a, v0, v1):
    """Position, speed and time are continuous across t1, t2 and the end; the
    acceleration never exceeds the limit (the cases are all feasible)."""
    seg = seg1(L, vmax, a, v0, v1)
    eps = 1e-9
    for tb in (seg.t1[0], seg.t2[0], seg.duration[0]):
        s_lo, s_hi = motion.s_at(seg, np.array([[tb - eps, tb + eps]]))[0]
        assert abs(s_hi - s_lo) < 2 * eps * max(vmax, v0, v1) + 1e-12
    for sb in (seg.s1[0], seg.s2[0]):
        v_lo, v_hi = motion.speed_at_s(seg, np.array([[sb - 1e-9, sb + 1e-9]]))[0]
        assert abs(v_hi - v_lo) < 1e-3
        t_lo, t_hi = motion.t_at(seg, np.array([[sb - 1e-9, sb + 1e-9]]))[0]
        assert 0 <= t_hi - t_lo < 1e-9
    t = np.linspace(0, seg.duration[0], 4001)
    s = motion.s_at(seg, t[None])[0]
    acc = np.diff(s, 2) / np.diff(t)[0] ** 2
    assert np.max(np.abs(acc)) <= a * (1 + 1e-3) + 1e-6
    v = motion.speed_at_s(seg, np.array([[0.0, L]]))[0]
    np.testing.assert_allclose(v, [v0, v1], atol=1e-9)


def test_exit_speed_continues_past_the_end():
    """Past its end a segment keeps its exit speed (a pass flows into the next
    segment); before its start it is at s = 0."""
    seg = seg1(80.0, 100.0, 2000.0, 100.0, 100.0)
    T = seg.duration[0]
    s = motion.s_at(seg, np.array([[-0.5, T + 0.25]]))[0]
    assert s[0] == 0.0
    assert s[1] == pytest.approx(80.0 + 100.0 * 0.25)


def test_infeasible_speed_change_ramps_harder():
    """Entering at 100 mm/s with only 1 mm to stop (needs 2.5 mm at a = 2000): the
    profile decelerates uniformly, v^2 = v0^2 - 2 a' s with a' = v0^2 / 2L, over
    2 L / v0."""
    L, v0 = 1.0, 100.0
    seg = seg1(L, 300.0, 2000.0, v0, 0.0)
    ap = v0**2 / (2 * L)
    s = np.linspace(0, L, 101)[None]
    np.testing.assert_allclose(motion.speed_at_s(seg, s)[0], np.sqrt(np.maximum(v0**2 - 2 * ap * s[0], 0)),
                               atol=1e-6)
    assert seg.duration[0] == pytest.approx(2 * L / v0)
    np.testing.assert_allclose(motion.s_at(seg, motion.t_at(seg, s))[0], s[0], atol=1e-9)


def test_zero_length_segment():
    for v in (0.0, 100.0):
        seg = seg1(0.0, v0=v, v1=v)
        assert seg.length[0] == 0.0 and seg.duration[0] == 0.0
        np.testing.assert_array_equal(seg.u, 0.0)
        np.testing.assert_array_equal(motion.point_at_s(seg, np.array([0.0])), seg.r0)
        assert motion.t_at(seg, np.array([0.0]))[0] == 0.0
        assert np.isfinite(motion.speed_at_s(seg, np.array([0.0]))).all()


def test_point_at_s_on_the_line():
    d = np.array([3.0, -4.0, 0.0])
    seg = seg1(50.0, direction=d)
    s = np.array([[0.0, 12.5, 50.0]])
    p = motion.point_at_s(seg, s)[0]
    np.testing.assert_allclose(p - seg.r0[0], s[0][:, None] * d / 5.0, atol=1e-12)
    np.testing.assert_allclose(p[-1], seg.r1[0], atol=1e-12)
    np.testing.assert_allclose(motion.point_at_t(seg, motion.t_at(seg, s)), motion.point_at_s(seg, s), atol=1e-9)


def test_batch_rows_are_independent():
    """A batch is many segments at once: each row equals the same segment planned alone."""
    rng = np.random.default_rng(7)
    b = 9
    r0 = rng.uniform(0, 300, (b, 3))
    r1 = r0 + rng.uniform(-60, 60, (b, 3))
    vmax = rng.uniform(50, 300, b)
    v0 = rng.uniform(0, 1, b) * vmax
    v1 = rng.uniform(0, 1, b) * vmax
    seg = motion.plan(r0, r1, vmax, XY_A, v0, v1)
    s = rng.uniform(0, 1, (b, 5)) * seg.length[:, None]
    t = rng.uniform(0, 1, (b, 5)) * seg.duration[:, None]
    for i in range(b):
        one = motion.plan(r0[i:i + 1], r1[i:i + 1], vmax[i], XY_A, v0[i], v1[i])
        assert one.duration[0] == seg.duration[i]
        np.testing.assert_array_equal(motion.t_at(one, s[i:i + 1]), motion.t_at(seg, s)[i:i + 1])
        np.testing.assert_array_equal(motion.s_at(one, t[i:i + 1]), motion.s_at(seg, t)[i:i + 1])
    # 1-D and 2-D query shapes agree
    np.testing.assert_array_equal(motion.t_at(seg, s[:, 0]), motion.t_at(seg, s)[:, 0])
    np.testing.assert_array_equal(motion.point_at_s(seg, s[:, 2]), motion.point_at_s(seg, s)[:, 2])
    # where a motion ends: time and position in one pass, the very bits of the two
    for s_end in (s[:, 1], seg.length, np.zeros(b), -s[:, 0], 2 * seg.length):
        t_end, r_end = motion.end_at_s(seg, s_end)
        assert t_end.tobytes() == motion.t_at(seg, s_end).tobytes()
        assert r_end.tobytes() == motion.point_at_s(seg, s_end).tobytes()


# ---- hypothesis laws -------------------------------------------------------------------
profiles = st.tuples(
    st.floats(0.01, 500.0),  # length
    st.floats(5.0, 400.0),  # vmax
    st.floats(100.0, 5000.0),  # a
    # v0 / vmax, v1 / vmax: rest or a real speed (the quadrature reference cannot
    # resolve a denormal exit speed's sqrt layer, which is no physical case)
    st.one_of(st.just(0.0), st.floats(0.01, 1.0)),
    st.one_of(st.just(0.0), st.floats(0.01, 1.0)),
    st.floats(-np.pi, np.pi),  # direction
)


@settings(max_examples=150, deadline=None)
@given(profiles, st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8))
def test_round_trip_and_monotone(p, fracs):
    L, vmax, a, f0, f1, ang = p
    seg = seg1(L, vmax, a, f0 * vmax, f1 * vmax, direction=(np.cos(ang), np.sin(ang), 0.0))
    s = np.sort(np.array(fracs)) * L
    t = motion.t_at(seg, s[None])[0]
    assert np.all(np.diff(t) >= -1e-12)
    assert np.all((t >= -1e-12) & (t <= seg.duration[0] + 1e-12))
    np.testing.assert_allclose(motion.s_at(seg, t[None])[0], s, rtol=0, atol=1e-9 * max(L, 1.0))
    tt = np.sort(np.array(fracs)) * seg.duration[0]
    ss = motion.s_at(seg, tt[None])[0]
    assert np.all(np.diff(ss) >= -1e-12)
    # near a stop ds/dt -> 0, so a rounding error in s costs up to sqrt(2 ds / a) in t
    np.testing.assert_allclose(motion.t_at(seg, ss[None])[0], tt, rtol=0,
                               atol=1e-9 + np.sqrt(2e-12 * max(L, 1.0) / a))
    # the module travels exactly L in exactly the planned duration
    assert motion.s_at(seg, seg.duration)[0] == pytest.approx(L, rel=1e-12, abs=1e-12)
    p_end = motion.point_at_s(seg, seg.length)
    np.testing.assert_allclose(p_end, seg.r1, atol=1e-9 * max(L, 1.0))


@settings(max_examples=150, deadline=None)
@given(profiles)
def test_feasible_profiles_are_time_optimal_envelopes(p):
    """When the speed change fits in the segment, the profile is the reference
    envelope: never faster than vmax, never accelerating harder than a, and
    the duration is that envelope's quadrature."""
    L, vmax, a, f0, f1, _ = p
    v0, v1 = f0 * vmax, f1 * vmax
    if abs(v1**2 - v0**2) > 2 * a * L:
        return  # infeasible: covered by test_infeasible_speed_change_ramps_harder
    seg = seg1(L, vmax, a, v0, v1)
    s = np.linspace(0, L, 301)[None]
    v = motion.speed_at_s(seg, s)[0]
    # at a stop v = sqrt(rounding of v^2): allow sqrt(2 a ds) with ds ~ 1e-13 L
    np.testing.assert_allclose(v, ref_speed(s[0], L, vmax, a, v0, v1), rtol=1e-9,
                               atol=1e-9 * vmax + np.sqrt(2e-13 * a * max(L, 1.0)))
    assert seg.duration[0] == pytest.approx(ref_time(L, L, vmax, a, v0, v1, n=4001), rel=1e-5)
    assert seg.a_up[0] <= a * (1 + 1e-9) and seg.a_dn[0] <= a * (1 + 1e-9)
