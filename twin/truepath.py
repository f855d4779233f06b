"""The true path of a module's axis near points on reported straight lines, and
the sensors' Newton refinements on it (twin-physics section 3), compiled.

A module reporting r = r0 + u s is truly at P(s) = G((1 + m) r + b) + tooth(r)
(`truth.true_xy`, the same map term by term). A refinement starts on the chord
between the true end points, within a few um of the switch, and searches no
farther. Over that travel the platen field (wavelengths >= 500 mm) is its value
and slope at the start: its curvature, at most sum A |k|^2 (4e-6 /mm at the
defaults), bends it by under 1e-9 mm over 20 um, and a point that travels
farther than that bound allows is evaluated afresh. The tooth (pitch 1 mm) is
evaluated exactly at every step, with its slope, so Newton converges
quadratically even on a pass that grazes a beam: a step costs two sines and two
cosines, not eight sines.

Each switch is one short loop of scalar steps (anchor, then NEWTON_STEPS
Newton steps: `_newton`), so the kernels run per switch, compiled by numba:
numpy would make a dozen temporaries of every batch per step. The beams' and
the round holes' kernels (`refine_line_switches`, `refine_circle_switches`:
one loop, `_refine_switches`, compiled for each) find their switches in the
event mask and gather each one's chord and target themselves; the polygon walls' are gathered by
the caller (chords.refine_line). They do the arithmetic numpy
did, in its order, with the same libm sines: the switch points are the same to
the last bit. A campaign and the interactive cell (a batch of one) call the
same kernels; numba caches them on disk (`cache=True`), so only the first run
on a machine compiles them (a few seconds; `python -m twin.warm` does it in
the install step, see twin/warm.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .compiled import nclip, nmax
from .truth import TWO_PI, CellTruth, platen_linear

#: the field's linearization error allowed before a point is evaluated afresh, mm
FIELD_TOL_MM = 1e-9

#: Newton steps with the path's own slope (quadratic): the tooth's curvature is ~0.08 /mm, so even
#: a pass 4 deg off a beam, its chord estimate ~60 um off, goes 60 um -> 2 um -> 2e-3 um -> 2e-9 um
NEWTON_STEPS = 3


def path_args(truth: CellTruth, module: int) -> tuple:
    """The truth's arrays for module `module`, as the kernels take them (per trial,
    the batch axis first), and the field's linear reach, mm."""
    reach = np.sqrt(2.0 * FIELD_TOL_MM / max(truth.field_curvature, 1e-300))
    gc, gs = platen_linear(truth)
    return (np.ascontiguousarray(truth.mod_scale[:, module]), np.ascontiguousarray(truth.b[:, module]),
            gc, gs, np.ascontiguousarray(truth.tooth_phase[:, module]),
            float(truth.tooth_amp), TWO_PI / truth.tooth_pitch, truth.field_amp, truth.field_k, truth.field_phase,
            float(reach))


@njit(cache=True, inline="always")
def _field(b, a, qx, qy, dqx, dqy, amp, k, ph):
    """The field of trial b, axis a at q: its value and its slope along the line
    (dq/ds = dq), the terms summed first to last."""
    v, w = 0.0, 0.0
    for t in range(amp.shape[2]):
        arg = k[b, a, t, 0] * qx + k[b, a, t, 1] * qy + ph[b, a, t]
        x = amp[b, a, t] * math.sin(arg)
        y = amp[b, a, t] * math.cos(arg) * (k[b, a, t, 0] * dqx + k[b, a, t, 1] * dqy)
        if t == 0:
            v, w = x, y
        else:
            v += x
            w += y
    return v, w


@njit(cache=True, inline="always")
def _anchor(ms, bm, amp, k, ph, b, r0x, r0y, ux, uy, s):
    """The field of trial b at s on the line r0 + u s: (s, field x, its slope, field y, its slope)."""
    ms1x, ms1y = 1.0 + ms[b, 0], 1.0 + ms[b, 1]
    qx, qy = ms1x * (r0x + ux * s) + bm[b, 0], ms1y * (r0y + uy * s) + bm[b, 1]
    fx, fxs = _field(b, 0, qx, qy, ms1x * ux, ms1y * uy, amp, k, ph)
    fy, fys = _field(b, 1, qx, qy, ms1x * ux, ms1y * uy, amp, k, ph)
    return s, fx, fxs, fy, fys


@njit(cache=True, inline="always")
def _at(ms, bm, gc, gs, tph, ta, tw, b, r0x, r0y, ux, uy, s, s0, fx, fxs, fy, fys):
    """The path of trial b along r0 + u s at s, (px, py, dpx, dpy), with the field
    linear about its anchor at s0 (value fx, fy; slope fxs, fys)."""
    ms1x, ms1y = 1.0 + ms[b, 0], 1.0 + ms[b, 1]
    dqx, dqy = ms1x * ux, ms1y * uy
    rx, ry = r0x + ux * s, r0y + uy * s
    ax, ay = tw * rx + tph[b, 0], tw * ry + tph[b, 1]
    qx, qy = ms1x * rx + bm[b, 0], ms1y * ry + bm[b, 1]
    ds = s - s0
    px = gc[b] * qx - gs[b] * qy + fx + fxs * ds + ta * math.sin(ax)
    py = gs[b] * qx + gc[b] * qy + fy + fys * ds + ta * math.sin(ay)
    dpx = (gc[b] * dqx - gs[b] * dqy) + fxs + ta * tw * math.cos(ax) * ux
    dpy = (gs[b] * dqx + gc[b] * dqy) + fys + ta * tw * math.cos(ay) * uy
    return px, py, dpx, dpy


@njit(cache=True)
def path_at(ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, rows, r0, u, s0, s):
    """(N, 2) true positions and (N, 2) slopes at s (N,) of the N points on lines
    r0 + u s (N, 2) of trial rows (N,), anchored at s0 (N,) first."""
    n = rows.shape[0]
    p, dp = np.empty((n, 2)), np.empty((n, 2))
    for i in range(n):
        b, r0x, r0y, ux, uy = rows[i], r0[i, 0], r0[i, 1], u[i, 0], u[i, 1]
        a0, fx, fxs, fy, fys = _anchor(ms, bm, amp, k, ph, b, r0x, r0y, ux, uy, s0[i])
        if not (abs(s[i] - a0) <= reach):  # travelled beyond the field's reach: anchored afresh
            a0, fx, fxs, fy, fys = _anchor(ms, bm, amp, k, ph, b, r0x, r0y, ux, uy, s[i])
        p[i, 0], p[i, 1], dp[i, 0], dp[i, 1] = _at(ms, bm, gc, gs, tph, ta, tw, b, r0x, r0y, ux, uy, s[i],
                                                   a0, fx, fxs, fy, fys)
    return p, dp


@njit(cache=True)
def refine_lines(ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, rows, r0, u, length, off, nn, qq, target, slope,
                 sv, steps):
    """Newton on the exact path for N switches against lines (gathered by the caller:
    chords.refine_line): the tool's signed distance nn . (p_true(s) + off - qq)
    equals `target`, from the chord's solution sv; `slope` (the chord's) is the
    step where the path's vanishes."""
    out = np.empty(rows.shape[0])
    for i in range(rows.shape[0]):
        out[i] = _newton(False, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, rows[i], r0[i, 0], r0[i, 1],
                         u[i, 0], u[i, 1], length[i], off[i, 0], off[i, 1], nn[i, 0], nn[i, 1], qq[i, 0], qq[i, 1],
                         target[i], slope[i], sv[i], steps)
    return out


@njit(cache=True)
def refine_line_switches(ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, r0, u, length, w, off, n, q, target, s, mask,
                         steps):
    """`_refine_switches` against lines (the beams), compiled for them."""
    return _refine_switches(False, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, r0, u, length, w, off, n, q, target,
                            s, mask, steps)


@njit(cache=True)
def refine_circle_switches(ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, r0, u, length, w, off, q, target, s, mask,
                           steps):
    """`_refine_switches` against circles (round holes: centres q), compiled for them."""
    return _refine_switches(True, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, r0, u, length, w, off, q, q, target,
                            s, mask, steps)


@njit(cache=True, inline="always")
def _refine_switches(circle, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, r0, u, length, w, off, n, q, target, s,
                     mask, steps):
    """`s` (B, K, G, 2) with every switch in `mask` taken to the exact path, on chord
    (b, c) (r0, u, length, w: chords.Chord's), the tool at `off` (B, 2) from the
    axis, against target g (B, G, 2 each): a line (normal n, through q; the signed
    distance target (B, K, G, 2)) or, `circle`, a round hole (centre q, radius
    target; n unused). The gathers are done here, not as numpy temporaries."""
    out = s.copy()
    for b in range(s.shape[0]):
        for c in range(s.shape[1]):
            for g in range(s.shape[2]):
                for e in range(s.shape[3]):
                    if mask[b, c, g, e]:
                        n0, n1 = n[b, g, 0], n[b, g, 1]
                        slope = n0 * w[b, c, 0] + n1 * w[b, c, 1]  # the chord's (chords.dot2's sum)
                        out[b, c, g, e] = _newton(circle, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, b,
                                                  r0[b, c, 0], r0[b, c, 1], u[b, c, 0], u[b, c, 1], length[b, c],
                                                  off[b, 0], off[b, 1], n0, n1, q[b, g, 0], q[b, g, 1],
                                                  target[b, c, g, e], slope, s[b, c, g, e], steps)
    return out


@njit(cache=True, inline="always")
def _newton(circle, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, b, r0x, r0y, ux, uy, length, ox, oy, n0, n1,
            qx, qy, target, slope, s, steps):
    """One switch of trial b on the line r0 + u s: `steps` Newton steps from s on the
    exact path, the tool at (ox, oy) from the axis, against a circle (centre q,
    radius target) or a line (normal n through q, signed distance target; the
    chord's `slope` is the step where the path's vanishes); s stays in [0, length]."""
    sl = slope if abs(slope) > 1e-12 else 1.0
    a0, fx, fxs, fy, fys = _anchor(ms, bm, amp, k, ph, b, r0x, r0y, ux, uy, s)
    for _ in range(steps):
        if not (abs(s - a0) <= reach):  # travelled beyond the field's reach: anchored afresh
            a0, fx, fxs, fy, fys = _anchor(ms, bm, amp, k, ph, b, r0x, r0y, ux, uy, s)
        px, py, dpx, dpy = _at(ms, bm, gc, gs, tph, ta, tw, b, r0x, r0y, ux, uy, s, a0, fx, fxs, fy, fys)
        dx, dy = px + ox - qx, py + oy - qy
        if circle:
            dist = math.sqrt(dx * dx + dy * dy)
            fp = (dpx * dx + dpy * dy) / nmax(dist, 1e-12)
            if abs(fp) > 1e-6:
                s = s - (dist - target) / fp
            s = nclip(s, 0.0, length)
        else:
            d = n0 * dpx + n1 * dpy
            if not abs(d) > 1e-12:
                d = sl
            g = n0 * dx + n1 * dy
            s = nclip(s - (g - target) / d, 0.0, length)
    return s
