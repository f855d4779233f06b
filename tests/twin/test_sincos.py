"""The truth's sine and cosine (twin.sincos): within one ulp of the true value
(judged against numpy's long double, 64-bit mantissa) at random arguments over
its range and at the hardest ones, the doubles nearest multiples of pi/2, where
the reduction cancels the most; odd and even to the bit; the vectorized loops
give a scalar call's very bits; beyond its range, infinities and NaN, libm's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.sincos import _PIO2_1, _PIO2_2, _PIO2_3, _PIO2_3T, MAX_ARG, sin_into, sincos, sincos_into

long_double = pytest.mark.skipif(np.finfo(np.longdouble).nmant < 63, reason="needs an 80-bit long double reference")


def ulps(ours: np.ndarray, x: np.ndarray, fn) -> np.ndarray:
    """|ours - true| in ulps of the true value rounded to a double."""
    ref = fn(x.astype(np.longdouble))
    return np.abs(ours.astype(np.longdouble) - ref) / np.spacing(np.abs(ref.astype(float))).astype(np.longdouble)


def both(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s, c = np.empty_like(x), np.empty_like(x)
    sincos_into(x, s, c)
    return s, c


def nearest_multiples(n: np.ndarray) -> np.ndarray:
    """The doubles nearest n pi/2: n times pi/2 in four parts, summed smallest first
    (n pi/2 rounded once; n * np.pi / 2 would drift off by n ulps of pi/2)."""
    return n * _PIO2_1 + (n * _PIO2_2 + (n * _PIO2_3 + n * _PIO2_3T))


@long_double
@pytest.mark.parametrize("lo, hi", [(-4.0, 4.0), (-1e4, 1e4), (-MAX_ARG, MAX_ARG)])
def test_within_one_ulp_at_random_arguments(lo, hi):
    x = np.random.default_rng(7).uniform(lo, hi, 200_000)
    s, c = both(x)
    assert ulps(s, x, np.sin).max() <= 1.0
    assert ulps(c, x, np.cos).max() <= 1.0


@long_double
def test_within_one_ulp_next_to_every_multiple_of_half_pi():
    """Every n up to 2^19, and each one's neighbouring doubles: the result is the small
    remainder, so any error in the reduction's pi/2 shows at full relative size
    (without the third round, cos at 413441.44719405076 is 1.06 ulp off)."""
    x = nearest_multiples(np.arange(1, 2**19, dtype=float))
    x = np.concatenate([x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)])
    s, c = both(x)
    assert ulps(s, x, np.sin).max() <= 1.0
    assert ulps(c, x, np.cos).max() <= 1.0
    assert both(np.array([413441.44719405076]))[1][0] == -2.2756539951781544e-16


def test_odd_and_even_to_the_bit():
    """Including the ties of x 2 / pi half-way between integers, near odd multiples of
    pi/4 (rounding them up, as floor(x + 0.5) does, broke the symmetry)."""
    x = np.concatenate([np.random.default_rng(2).uniform(0, 1e4, 50_000), np.arange(1, 20_000) * (np.pi / 4)])
    s, c = both(x)
    sm, cm = both(-x)
    assert sm.tobytes() == (-s).tobytes()
    assert cm.tobytes() == c.tobytes()


def test_vectorized_loops_give_the_scalar_bits():
    x = np.random.default_rng(3).uniform(-3e3, 3e3, 10_001)  # odd: the loop's scalar tail too
    s, c = both(x)
    only = np.empty_like(x)
    sin_into(x, only)
    one = np.array([sincos(v) for v in x[:2_000]])
    assert s.tobytes() == only.tobytes()
    assert s[:2_000].tobytes() == one[:, 0].tobytes()
    assert c[:2_000].tobytes() == one[:, 1].tobytes()


def test_agrees_with_libm_almost_always():
    """Both within one ulp, so mostly the same double: the kernels' results moved by
    at most an ulp of a sine when they left libm."""
    x = np.random.default_rng(5).uniform(-1e3, 1e3, 100_000)
    s, _ = both(x)
    libm = np.array([math.sin(v) for v in x])
    assert np.mean(s == libm) > 0.9
    assert np.all(np.abs(s - libm) <= np.spacing(np.abs(libm)))


def test_beyond_the_range_and_special_values_are_libms():
    x = np.array([MAX_ARG, -MAX_ARG * 3, 1e19, -1e300, np.inf, -np.inf, np.nan])
    s, c = both(x)
    only = np.empty_like(x)
    sin_into(x, only)
    assert s[:4].tobytes() == np.array([math.sin(v) for v in x[:4]]).tobytes()
    assert c[:4].tobytes() == np.array([math.cos(v) for v in x[:4]]).tobytes()
    assert np.isnan(s[4:]).all() and np.isnan(c[4:]).all()
    np.testing.assert_array_equal(only, s)
    assert np.all(np.abs(s[:4]) <= 1.0)
    z, one = both(np.array([0.0, -0.0]))
    assert np.signbit(z).tolist() == [False, True] and z.tolist() == [0.0, 0.0] and one.tolist() == [1.0, 1.0]
