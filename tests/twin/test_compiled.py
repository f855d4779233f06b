"""The kernels' float helpers (twin.compiled) are numpy's own semantics, bit for
bit, on every pair of the values where max, min and clip can differ: signed
zeros, NaN and infinities (Python's max(-0.0, 0.0) is -0.0; np.maximum's is 0.0)."""

import itertools

import numpy as np
import pytest

from twin.compiled import nclip, nmax, nmin

SPECIAL = [-0.0, 0.0, 1.0, -1.0, 2.5e-300, np.nan, np.inf, -np.inf]


def bits(x) -> bytes:
    return np.asarray(x, dtype=float).tobytes()


@pytest.mark.parametrize("ours, numpys", [(nmax, np.maximum), (nmin, np.minimum)])
def test_max_and_min_are_numpys(ours, numpys):
    for a, b in itertools.product(SPECIAL, SPECIAL):
        assert bits(ours(a, b)) == bits(numpys(np.array(a), np.array(b))), (a, b)


def test_clip_is_numpys():
    for x, lo, hi in itertools.product(SPECIAL, SPECIAL, SPECIAL):
        assert bits(nclip(x, lo, hi)) == bits(np.clip(np.array([x]), lo, np.array([hi]))[0]), (x, lo, hi)


def test_pythons_max_is_not_numpys():
    """What the helpers are for: the builtin differs on a signed zero."""
    assert bits(max(-0.0, 0.0)) != bits(np.maximum(-0.0, 0.0))
