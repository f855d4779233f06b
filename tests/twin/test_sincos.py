"""The truth's sine and cosine (twin.sincos): within one ulp of the true value
(judged against numpy's long double, 64-bit mantissa), at random arguments over
the truth's range and at the hardest ones, next to multiples of pi/2 where the
reduction cancels; the vectorized loops give a scalar call's very bits; signed
zero, NaN and infinities as libm gives them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.sincos import MAX_ARG, sin_into, sincos, sincos_into

pytestmark = pytest.mark.skipif(np.finfo(np.longdouble).nmant < 63, reason="needs an 80-bit long double reference")


def ulps(ours: np.ndarray, x: np.ndarray, fn) -> np.ndarray:
    """|ours - true| in ulps of the true value rounded to a double."""
    ref = fn(x.astype(np.longdouble))
    return np.abs(ours.astype(np.longdouble) - ref) / np.spacing(np.abs(ref.astype(float))).astype(np.longdouble)


def both(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s, c = np.empty_like(x), np.empty_like(x)
    sincos_into(x, s, c)
    return s, c


@pytest.mark.parametrize("lo, hi", [(-4.0, 4.0), (-1e4, 1e4), (-MAX_ARG, MAX_ARG)])
def test_within_one_ulp_at_random_arguments(lo, hi):
    x = np.random.default_rng(7).uniform(lo, hi, 200_000)
    s, c = both(x)
    assert ulps(s, x, np.sin).max() <= 1.0
    assert ulps(c, x, np.cos).max() <= 1.0


def test_within_one_ulp_next_to_multiples_of_half_pi():
    """x the doubles nearest n pi/2 (and their neighbours): the result is the small
    remainder, so any error in the reduction's pi/2 shows at full relative size."""
    n = np.concatenate([np.arange(1, 20_000), np.geomspace(2e4, MAX_ARG / (np.pi / 2), 2_000).round()])
    x = n * (np.pi / 2)
    x = np.concatenate([x, -x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)])
    s, c = both(x)
    assert ulps(s, x, np.sin).max() <= 1.0
    assert ulps(c, x, np.cos).max() <= 1.0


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


def test_special_values():
    s, c = both(np.array([0.0, -0.0, np.nan, np.inf, -np.inf]))
    assert np.signbit(s[:2]).tolist() == [False, True] and s[0] == 0.0 and s[1] == 0.0
    assert c[:2].tolist() == [1.0, 1.0]
    assert np.isnan(s[2:]).all() and np.isnan(c[2:]).all()
