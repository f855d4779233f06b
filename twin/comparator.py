"""The two-level comparator every sensor follows (twin-physics section 3), over
one straight segment per target (a beam, a hole): the signal crosses into the
target through its enter level (a beam breaks, the spot reads HOLE), then out
through its leave level (a beam makes, the spot reads SURFACE). The leave
level's noise is the pending one where the target is entered at the start,
else the one drawn at the enter (`fresh_in`); the leave draws the next
(`fresh_out`). So a sensor never switches back at the edge where it just
switched, and every switch's level noise is an independent draw.

Written once per kind of caller: `entered` and `left` for the compiled kernels
(the beams', twin.sensors; the round holes', twin.holeshape), `step` for numpy
callers (polygonal holes, whose enter and leave are vectorized over edges).
test_sensors checks that the two agree."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def entered(ok, inside, s_in, length):
    """Whether the signal crosses the enter level at s_in within [0, length], from outside."""
    return ok and not inside and s_in >= 0 and s_in <= length


@njit(cache=True, inline="always")
def left(ok, inside, came_in, s_in, s_out, length, fresh_in, fresh_out, pend):
    """Whether the signal then crosses the leave level at s_out (after the enter, if
    any) within the segment; returns (left, pending noise after, inside at the end)."""
    out = ok and (inside or came_in) and s_out >= (s_in if came_in else 0.0) and s_out <= length
    pend = fresh_out if out else (fresh_in if came_in else pend)
    return out, pend, (inside or came_in) and not out


def step(inside, pend, fresh_in, fresh_out, enter, leave, length, ok):
    """`entered` and `left` over arrays of targets: `enter(pend)` gives (path
    coordinate, level) of the signal crossing into the target with the pending
    level noise; `leave(noise)` the same out of it. Returns (s_in, s_out,
    entered, left, level_in, level_out, pending noise after, inside at the end)."""
    s_in, lvl_in = enter(pend)
    v_in = ok & ~inside & (s_in >= 0) & (s_in <= length)
    s_out, lvl_out = leave(np.where(v_in, fresh_in, pend))
    v_out = ok & (inside | v_in) & (s_out >= np.where(v_in, s_in, 0.0)) & (s_out <= length)
    pend = np.where(v_out, fresh_out, np.where(v_in, fresh_in, pend))
    return s_in, s_out, v_in, v_out, lvl_in, lvl_out, pend, (inside | v_in) & ~v_out
