"""Helpers for the numba kernels (twin.truepath, twin.truth, twin.motion): numpy's
own float semantics, so a compiled loop gives the very bits the numpy code it
replaces gave. np.maximum(a, b) is `a if a > b else b` (so maximum(-0.0, 0.0)
is 0.0, where Python's max gives -0.0), NaN from either side; np.clip(x, lo,
hi) is minimum(maximum(x, lo), hi)."""

from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def nmax(a, b):
    """np.maximum(a, b) on two floats."""
    if a != a:
        return a
    return a if a > b else b


@njit(cache=True, inline="always")
def nmin(a, b):
    """np.minimum(a, b) on two floats."""
    if a != a:
        return a
    return a if a < b else b


@njit(cache=True, inline="always")
def nclip(x, lo, hi):
    """np.clip(x, lo, hi) on floats."""
    return nmin(nmax(x, lo), hi)
