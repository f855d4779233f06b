"""Straight-line motion segments with trapezoidal speed profiles, batch-first.

A segment runs from `r0` to `r1` (reported coordinates, mm, shape (B, 3)) with
entry speed `v0`, exit speed `v1`, cruise limit `vmax` and acceleration `a`
(mm/s, mm/s^2, shape (B,) or scalar). Path coordinate `s` (mm) maps to time `t`
(s) and back in closed form; nothing here steps time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
    d = r1 - r0
    length = np.linalg.norm(d, axis=-1)
    safe_len = np.where(length > 0, length, 1.0)
    u = d / safe_len[:, None] * (length > 0)[:, None]
    vmax = np.broadcast_to(np.asarray(vmax, dtype=float), (b,))
    a = np.broadcast_to(np.asarray(a, dtype=float), (b,))
    v0 = np.broadcast_to(np.asarray(v0, dtype=float), (b,))
    v1 = np.broadcast_to(np.asarray(v1, dtype=float), (b,))
    # peak speed: cruise at vmax if the ramps fit, else a triangle
    vtri = np.sqrt(a * length + 0.5 * (v0**2 + v1**2))
    vp = np.minimum(vmax, vtri)
    vp = np.maximum(vp, np.maximum(v0, v1))  # a too-short segment keeps its entry/exit speed
    ramp_up = np.clip((vp**2 - v0**2) / (2 * a), 0, None)
    ramp_dn = np.clip((vp**2 - v1**2) / (2 * a), 0, None)
    scale = np.where(ramp_up + ramp_dn > length, length / np.maximum(ramp_up + ramp_dn, 1e-300), 1.0)
    ramp_up, ramp_dn = ramp_up * scale, ramp_dn * scale
    # an infeasible speed change over a too-short segment ramps harder than `a`
    a_up = np.where(ramp_up > 0, (vp**2 - v0**2) / np.maximum(2 * ramp_up, 1e-300), a)
    a_dn = np.where(ramp_dn > 0, (vp**2 - v1**2) / np.maximum(2 * ramp_dn, 1e-300), a)
    s1 = ramp_up
    s2 = length - ramp_dn
    t1 = np.where(ramp_up > 0, 2 * ramp_up / np.maximum(v0 + vp, 1e-300), 0.0)
    t_cruise = np.where(vp > 0, (s2 - s1) / np.maximum(vp, 1e-300), 0.0)
    t2 = t1 + t_cruise
    t3 = np.where(ramp_dn > 0, 2 * ramp_dn / np.maximum(v1 + vp, 1e-300), 0.0)
    return Segment(r0, r1, length, u, v0.copy(), v1.copy(), vp, a.copy(), a_up, a_dn,
                   s1, s2, t1, t2, t2 + t3)


def _accel(seg: Segment) -> tuple[np.ndarray, np.ndarray]:
    return seg.a_up, seg.a_dn


def s_at(seg: Segment, t: np.ndarray) -> np.ndarray:
    """Path coordinate (mm) at time t (s) since the segment's start; t is (B,) or (B, E).

    Past the end the module keeps its exit speed (a pass continues into the next
    segment); before the start it is at s = 0."""
    t = np.asarray(t, dtype=float)
    ex = (lambda x: x) if t.ndim == 1 else (lambda x: x[:, None])
    up, dn = _accel(seg)
    v0, vp, v1 = ex(seg.v0), ex(seg.vp), ex(seg.v1)
    t1, t2, T = ex(seg.t1), ex(seg.t2), ex(seg.duration)
    s1, s2, L = ex(seg.s1), ex(seg.s2), ex(seg.length)
    tt = np.maximum(t, 0.0)
    ramp = v0 * tt + 0.5 * ex(up) * tt**2
    cruise = s1 + vp * (tt - t1)
    tau = tt - t2
    dec = s2 + vp * tau - 0.5 * ex(dn) * tau**2
    after = L + v1 * (tt - T)
    return np.where(tt < t1, ramp, np.where(tt < t2, cruise, np.where(tt < T, dec, after)))


def t_at(seg: Segment, s: np.ndarray) -> np.ndarray:
    """Time (s) at which the segment reaches path coordinate s (mm); s is (B,) or (B, E)."""
    s = np.asarray(s, dtype=float)
    ex = (lambda x: x) if s.ndim == 1 else (lambda x: x[:, None])
    up, dn = _accel(seg)
    up, dn = ex(up), ex(dn)
    v0, vp = ex(seg.v0), ex(seg.vp)
    t1, t2 = ex(seg.t1), ex(seg.t2)
    s1, s2 = ex(seg.s1), ex(seg.s2)
    ss = np.clip(s, 0.0, ex(seg.length))
    with np.errstate(divide="ignore", invalid="ignore"):
        ramp = np.where(up > 0, (np.sqrt(np.maximum(v0**2 + 2 * up * ss, 0)) - v0) / up,
                        ss / np.maximum(v0, 1e-300))
        cruise = t1 + (ss - s1) / np.maximum(vp, 1e-300)
        sig = ss - s2
        dec = t2 + np.where(dn > 0, (vp - np.sqrt(np.maximum(vp**2 - 2 * dn * sig, 0))) / dn,
                            sig / np.maximum(vp, 1e-300))
    return np.where(ss < s1, ramp, np.where(ss < s2, cruise, dec))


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
    s = np.asarray(s, dtype=float)
    if s.ndim == 1:
        return seg.r0 + seg.u * s[:, None]
    return seg.r0[:, None, :] + seg.u[:, None, :] * s[..., None]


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
