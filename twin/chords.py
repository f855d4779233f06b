"""Straight segments of a module's reported path and the true tool path along
them (twin-physics section 3): the chord between the true end points, on which
every switching condition has a closed form, and the Newton steps on the exact
path that take a switch from there to well below 0.001 um."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import truepath
from .compiled import nmax, nmin
from .truepath import path_args, refine_lines


@dataclass(frozen=True)
class Chord:
    """A batch of straight xy segments and their true tool paths."""

    r0: np.ndarray  # (B, K, 2) reported start
    u: np.ndarray  # (B, K, 2) reported unit direction
    length: np.ndarray  # (B, K) reported length
    p0: np.ndarray  # (B, K, 2) true tool position at s = 0
    w: np.ndarray  # (B, K, 2) true tool displacement per reported mm along the chord


def dot2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The dot product over a last axis of length 2: a0 b0 + a1 b1, the very sum
    np.sum(a * b, axis=-1) makes, without the reduction's overhead on small rows."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def chord(p0: np.ndarray, p1: np.ndarray, offset: np.ndarray, r0: np.ndarray, r1: np.ndarray) -> Chord:
    """Chords for segments r0 -> r1 (B, K, 2) reported xy whose module axis is
    truly at p0 -> p1 (B, K, 2); the tool sits at `offset` (B, 2) from the axis."""
    return Chord(r0, *_chord(p0, p1, offset, r0, r1))


@njit(cache=True)
def _chord(p0, p1, offset, r0, r1):
    """(u, length, tool start, w) of each chord: numpy's arithmetic in its order
    (np.linalg.norm of two is the square root of a0 a0 + a1 a1): the same bits."""
    b, k = r0.shape[0], r0.shape[1]
    u, length, q, w = np.empty((b, k, 2)), np.empty((b, k)), np.empty((b, k, 2)), np.empty((b, k, 2))
    for i in range(b):
        for j in range(k):
            d0, d1 = r1[i, j, 0] - r0[i, j, 0], r1[i, j, 1] - r0[i, j, 1]
            n = math.sqrt(d0 * d0 + d1 * d1)
            safe = n if n > 0 else 1.0
            u[i, j, 0], u[i, j, 1] = d0 / safe, d1 / safe
            length[i, j] = n
            q[i, j, 0], q[i, j, 1] = p0[i, j, 0] + offset[i, 0], p0[i, j, 1] + offset[i, 1]
            w[i, j, 0], w[i, j, 1] = (p1[i, j, 0] - p0[i, j, 0]) / safe, (p1[i, j, 1] - p0[i, j, 1]) / safe
    return u, length, q, w


def at_rest(p: np.ndarray) -> Chord:
    """A tool standing truly at p (B, 2), as chords of length 0 (K = 1), for tests of where it is
    (`reaches_box`); their reported start is p too."""
    b = p.shape[0]
    return Chord(p[:, None], np.zeros((b, 1, 2)), np.zeros((b, 1)), np.ascontiguousarray(p)[:, None],
                 np.zeros((b, 1, 2)))


@njit(cache=True)
def reaches_box(q, w, length, rad, xlo, xhi, ylo, yhi):
    """(B,) whether each trial's first chord, its tool at q + w s (B, K, 2), swept
    over [0, length] and widened by rad (B,), overlaps the box (open bounds)."""
    out = np.empty(q.shape[0], np.bool_)
    for i in range(q.shape[0]):
        a0, a1 = q[i, 0, 0], q[i, 0, 1]
        b0, b1 = a0 + w[i, 0, 0] * length[i, 0], a1 + w[i, 0, 1] * length[i, 0]
        r = rad[i]
        out[i] = (nmax(a0, b0) + r > xlo) and (nmin(a0, b0) - r < xhi) and \
            (nmax(a1, b1) + r > ylo) and (nmin(a1, b1) - r < yhi)
    return out


def refine_line(truth, module: int, offset: np.ndarray, ch: Chord, ib: np.ndarray, ik: np.ndarray,
                nn: np.ndarray, qq: np.ndarray, target: np.ndarray, slope: np.ndarray, sv: np.ndarray) -> np.ndarray:
    """Newton on the exact path for N switches against lines: the tool's signed
    distance nn . (p_true(s) - qq) (N,) equals `target`, on chord (ib, ik) (N,) each,
    from the chord's solution sv (N,), with the path's own derivative (twin.truepath's kernel);
    `slope` (the chord's) is the step where the path's vanishes (grazing)."""
    return refine_lines(*path_args(truth, module), ib, ch.r0[ib, ik], ch.u[ib, ik], ch.length[ib, ik], offset[ib],
                        nn, qq, target, slope, sv, truepath.NEWTON_STEPS)
