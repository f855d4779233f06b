"""Helpers for the numba kernels (twin.truepath, twin.truth, twin.motion): numpy's
own float semantics, so a compiled loop gives the very bits the numpy code it
replaces gave. np.maximum(a, b) is `a if a > b else b` (so maximum(-0.0, 0.0)
is 0.0, where Python's max gives -0.0), NaN from either side; np.clip(x, lo,
hi) is minimum(maximum(x, lo), hi). And two row writes the executor's commit
makes at every motion (`put_rows`, `fill_rows`: np.copyto with a row mask,
without its broadcast)."""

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


@njit(cache=True)
def put_rows(dst, src, mask):
    """dst[i] = src[i] where mask[i]: np.copyto(dst, src, where=mask[:, None]) on rows."""
    for i in range(dst.shape[0]):
        if mask[i]:
            for j in range(dst.shape[1]):
                dst[i, j] = src[i, j]


@njit(cache=True)
def fill_rows(dst, value, mask):
    """dst[i] = value where mask[i]."""
    for i in range(dst.shape[0]):
        if mask[i]:
            for j in range(dst.shape[1]):
                dst[i, j] = value
