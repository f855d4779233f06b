"""The kernels' float helpers (twin.compiled) are numpy's own semantics, bit for
bit, on every pair of the values where max, min and clip can differ: signed
zeros, NaN and infinities (Python's max(-0.0, 0.0) is -0.0; np.maximum's is 0.0)."""

import itertools

import numpy as np
import pytest

from twin.compiled import fill_rows, nclip, nmax, nmin, put_rows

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


def test_row_writes_are_copyto_with_a_row_mask():
    """put_rows / fill_rows write the masked rows of a strided view (a module's column
    of the state) as np.copyto(where=mask[:, None]) does, and no other element."""
    rng = np.random.default_rng(3)
    base = rng.standard_normal((7, 2, 2))
    src = rng.standard_normal((7, 2))
    src[0, 0] = -0.0
    mask = np.array([True, False, True, True, False, False, True])
    for ours, value in ((put_rows, src), (fill_rows, 0.0)):
        want, got = base.copy(), base.copy()
        np.copyto(want[:, 1], value, where=mask[:, None])
        ours(got[:, 1], value, mask)
        assert got.tobytes() == want.tobytes()
