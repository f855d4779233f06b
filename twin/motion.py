"""Straight-line motion segments with trapezoidal speed profiles, batch-first.

A segment runs from `r0` to `r1` (reported coordinates, mm, shape (B, 3)) with
entry speed `v0`, exit speed `v1`, cruise limit `vmax` and acceleration `a`
(mm/s, mm/s^2, shape (B,) or scalar). Path coordinate `s` (mm) maps to time `t`
(s) and back in closed form; nothing here steps time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .compiled import nclip, nmax, nmin


@dataclass(frozen=True)
class Segment:
    r0: np.ndarray  # (B, 3) start, reported, mm
    r1: np.ndarray  # (B, 3) end, reported, mm
    length: np.ndarray  # (B,) mm
    u: np.ndarray  # (B, 3) unit direction (zero for a null segment)
    v0: np.ndarray  # (B,) entry speed mm/s
    v1: np.ndarray  # (B,) exit speed mm/s
    vp: np.ndarray  # (B,) peak speed mm/s
    a: np.ndarray  # (B,) acceleration limit mm/s^2
    a_up: np.ndarray  # (B,) acceleration of the first ramp
    a_dn: np.ndarray  # (B,) deceleration of the last ramp
    s1: np.ndarray  # (B,) end of the acceleration ramp, mm
    s2: np.ndarray  # (B,) end of the cruise, mm
    t1: np.ndarray  # (B,) s
    t2: np.ndarray  # (B,) s
    duration: np.ndarray  # (B,) s

    @property
    def batch(self) -> int:
        return self.r0.shape[0]


def plan(r0: np.ndarray, r1: np.ndarray, vmax, a, v0=0.0, v1=0.0) -> Segment:
    """Plan a trapezoidal (or triangular) profile along the straight line r0 -> r1."""
    r0 = np.asarray(r0, dtype=float)
    r1 = np.asarray(r1, dtype=float)
    b = r0.shape[0]
    vmax, a, v0, v1 = (_per_row(x, b) for x in (vmax, a, v0, v1))
    return Segment(r0, r1, *_plan(np.ascontiguousarray(r0), np.ascontiguousarray(r1), vmax, a, v0, v1))


def _per_row(x, b: int) -> np.ndarray:
    """x (a number, or one per row) as a new (B,) float array."""
    if isinstance(x, (int, float)):
        return np.full(b, float(x))
    return np.array(np.broadcast_to(np.asarray(x, dtype=float), (b,)))


@njit(cache=True)
def _plan(r0, r1, vmax, a, v0, v1):
    """The profile of each row (numpy's arithmetic in its order: the same bits)."""
    b, n = r0.shape
    length, u = np.empty(b), np.empty((b, n))
    vp, a_up, a_dn, s1, s2, t1, t2, dur = (np.empty(b), np.empty(b), np.empty(b), np.empty(b), np.empty(b),
                                           np.empty(b), np.empty(b), np.empty(b))
    for i in range(b):
        sq = 0.0
        for j in range(n):
            sq += (r1[i, j] - r0[i, j]) * (r1[i, j] - r0[i, j])
        L = np.sqrt(sq)
        safe, on = (L, 1.0) if L > 0 else (1.0, 0.0)
        for j in range(n):
            u[i, j] = (r1[i, j] - r0[i, j]) / safe * on
        # peak speed: cruise at vmax if the ramps fit, else a triangle
        vtri = np.sqrt(a[i] * L + 0.5 * (v0[i] * v0[i] + v1[i] * v1[i]))
        p = nmax(nmin(vmax[i], vtri), nmax(v0[i], v1[i]))  # a too-short segment keeps its entry/exit speed
        up = nmax((p * p - v0[i] * v0[i]) / (2 * a[i]), 0.0)
        dn = nmax((p * p - v1[i] * v1[i]) / (2 * a[i]), 0.0)
        scale = L / nmax(up + dn, 1e-300) if up + dn > L else 1.0
        up, dn = up * scale, dn * scale
        # an infeasible speed change over a too-short segment ramps harder than `a`
        a_up[i] = (p * p - v0[i] * v0[i]) / nmax(2 * up, 1e-300) if up > 0 else a[i]
        a_dn[i] = (p * p - v1[i] * v1[i]) / nmax(2 * dn, 1e-300) if dn > 0 else a[i]
        length[i], vp[i], s1[i], s2[i] = L, p, up, L - dn
        t1[i] = 2 * up / nmax(v0[i] + p, 1e-300) if up > 0 else 0.0
        t2[i] = t1[i] + ((s2[i] - s1[i]) / nmax(p, 1e-300) if p > 0 else 0.0)
        dur[i] = t2[i] + (2 * dn / nmax(v1[i] + p, 1e-300) if dn > 0 else 0.0)
    return length, u, v0, v1, vp, a, a_up, a_dn, s1, s2, t1, t2, dur


def _accel(seg: Segment) -> tuple[np.ndarray, np.ndarray]:
    return seg.a_up, seg.a_dn


def _rows(seg: Segment, x: np.ndarray):
    """x (B,) or (B, E) as (B, E) floats, and how to give the result x's shape."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        return np.ascontiguousarray(x[:, None]), lambda y: y[:, 0]
    return np.ascontiguousarray(x), lambda y: y


def s_at(seg: Segment, t: np.ndarray) -> np.ndarray:
    """Path coordinate (mm) at time t (s) since the segment's start; t is (B,) or (B, E).

    Past the end the module keeps its exit speed (a pass continues into the next
    segment); before the start it is at s = 0."""
    tt, shape = _rows(seg, t)
    return shape(_s_at(tt, seg.v0, seg.vp, seg.v1, seg.a_up, seg.a_dn, seg.t1, seg.t2, seg.duration,
                       seg.s1, seg.s2, seg.length))


@njit(cache=True)
def _s_at(t, v0, vp, v1, up, dn, t1, t2, T, s1, s2, L):
    out = np.empty(t.shape)
    for i in range(t.shape[0]):
        for e in range(t.shape[1]):
            tt = nmax(t[i, e], 0.0)
            if tt < t1[i]:
                out[i, e] = v0[i] * tt + 0.5 * up[i] * (tt * tt)
            elif tt < t2[i]:
                out[i, e] = s1[i] + vp[i] * (tt - t1[i])
            elif tt < T[i]:
                tau = tt - t2[i]
                out[i, e] = s2[i] + vp[i] * tau - 0.5 * dn[i] * (tau * tau)
            else:
                out[i, e] = L[i] + v1[i] * (tt - T[i])
    return out


def t_at(seg: Segment, s: np.ndarray) -> np.ndarray:
    """Time (s) at which the segment reaches path coordinate s (mm); s is (B,) or (B, E)."""
    ss, shape = _rows(seg, s)
    return shape(_t_at(ss, seg.v0, seg.vp, seg.a_up, seg.a_dn, seg.t1, seg.t2, seg.s1, seg.s2, seg.length))


@njit(cache=True, inline="always")
def _t_of(s, v0, vp, up, dn, t1, t2, s1, s2, L):
    """Time at path coordinate s of one row's profile."""
    ss = nclip(s, 0.0, L)
    if ss < s1:
        if up > 0:
            return (np.sqrt(nmax(v0 * v0 + 2 * up * ss, 0.0)) - v0) / up
        return ss / nmax(v0, 1e-300)
    if ss < s2:
        return t1 + (ss - s1) / nmax(vp, 1e-300)
    sig = ss - s2
    if dn > 0:
        return t2 + (vp - np.sqrt(nmax(vp * vp - 2 * dn * sig, 0.0))) / dn
    return t2 + sig / nmax(vp, 1e-300)


@njit(cache=True)
def _t_at(s, v0, vp, up, dn, t1, t2, s1, s2, L):
    out = np.empty(s.shape)
    for i in range(s.shape[0]):
        for e in range(s.shape[1]):
            out[i, e] = _t_of(s[i, e], v0[i], vp[i], up[i], dn[i], t1[i], t2[i], s1[i], s2[i], L[i])
    return out


def end_at_s(seg: Segment, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(time (B,), reported position (B, 3)) at path coordinate s (B,): `t_at` and
    `point_at_s` in one pass (where a motion ends)."""
    return _end_at(np.ascontiguousarray(seg.r0), seg.u, np.asarray(s, dtype=float), seg.v0, seg.vp, seg.a_up,
                   seg.a_dn, seg.t1, seg.t2, seg.s1, seg.s2, seg.length)


@njit(cache=True)
def _end_at(r0, u, s, v0, vp, up, dn, t1, t2, s1, s2, L):
    t, out = np.empty(s.shape[0]), np.empty(r0.shape)
    for i in range(s.shape[0]):
        t[i] = _t_of(s[i], v0[i], vp[i], up[i], dn[i], t1[i], t2[i], s1[i], s2[i], L[i])
        for c in range(r0.shape[1]):
            out[i, c] = r0[i, c] + u[i, c] * s[i]
    return t, out


def speed_at_s(seg: Segment, s: np.ndarray) -> np.ndarray:
    """Speed (mm/s) at path coordinate s."""
    s = np.asarray(s, dtype=float)
    ex = (lambda x: x) if s.ndim == 1 else (lambda x: x[:, None])
    up, dn = _accel(seg)
    ss = np.clip(s, 0.0, ex(seg.length))
    ramp = np.sqrt(np.maximum(ex(seg.v0) ** 2 + 2 * ex(up) * ss, 0))
    dec = np.sqrt(np.maximum(ex(seg.vp) ** 2 - 2 * ex(dn) * (ss - ex(seg.s2)), 0))
    return np.where(ss < ex(seg.s1), ramp, np.where(ss < ex(seg.s2), ex(seg.vp), dec))


def point_at_s(seg: Segment, s: np.ndarray) -> np.ndarray:
    """Reported position (mm) at path coordinate s: (B,) -> (B, 3), (B, E) -> (B, E, 3)."""
    ss, shape = _rows(seg, s)
    return shape(_point_at_s(np.ascontiguousarray(seg.r0), seg.u, ss))


@njit(cache=True)
def _point_at_s(r0, u, s):
    out = np.empty(s.shape + (r0.shape[1],))
    for i in range(s.shape[0]):
        for e in range(s.shape[1]):
            for c in range(r0.shape[1]):
                out[i, e, c] = r0[i, c] + u[i, c] * s[i, e]
    return out


def point_at_t(seg: Segment, t: np.ndarray) -> np.ndarray:
    return point_at_s(seg, s_at(seg, t))


def position_at_event(event: dict, t_s: float) -> np.ndarray:
    """Reported position (3,) at simulated time t_s during a `motion` event of
    the event stream (before it: its start; after it: where it ended). The
    viewer and playback use this, so they animate exactly the planned profile."""
    seg = plan(np.array([event["from_mm"]]), np.array([event["planned_to_mm"]]), event["vmax_mm_s"],
               event["accel_mm_s2"], event["v0_mm_s"], event["v1_mm_s"])
    t = min(max(t_s - event["t_s"], 0.0), event["duration_s"])
    return point_at_t(seg, np.array([t]))[0]
