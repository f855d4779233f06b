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

The switches of a call are gathered into rows (`_newton_all`) and stepped
together: the field's anchor for every switch, then each Newton step's tooth,
with every step's sines and cosines as one vectorized loop (twin.sincos), so the
kernels run compiled by numba and numpy makes none of its dozen temporaries of
every batch per step. The beams' and the round holes' kernels
(`refine_line_switches`, `refine_circle_switches`: one gather,
`_refine_switches`, compiled for each) find their switches in the event mask and
gather each one's chord and target themselves; the polygon walls' are gathered
by the caller (chords.refine_line). They do numpy's arithmetic in its order;
the sines are twin.sincos's, within an ulp of libm's (the same bits on about 97%
of arguments). Against libm's sines, about 2 switches in 10,000 move, by at most
1.4e-13 mm (measured on 3,000-trial batches), far below what any report rounds
to. A campaign and the interactive cell (a batch of one) call the same kernels;
numba caches them on disk (`cache=True`), so only the first run on a machine
compiles them (40-50 s on a 2-core machine; `python -m twin.warm` does it in the
install step, see twin/warm.py; twin.kernel_cache drops them when a helper they
inline changes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .compiled import nclip, nmax
from .sincos import BLOCK, sincos_into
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


#: the columns of a gathered switch's geometry (`_newton_all`'s `geo`, one row a switch; its
#: line r0 + u s is passed beside it)
LENGTH, OX, OY, N0, N1, QX, QY, TARGET, SLOPE = range(9)
GEO_COLUMNS = 9


@njit(cache=True, inline="always")
def _set_geo(geo, j, length, ox, oy, n0, n1, qx, qy, target, slope):
    """Row j of a gathered switches' `geo`."""
    geo[j, LENGTH], geo[j, OX], geo[j, OY] = length, ox, oy
    geo[j, N0], geo[j, N1], geo[j, QX], geo[j, QY] = n0, n1, qx, qy
    geo[j, TARGET], geo[j, SLOPE] = target, slope


@njit(cache=True)
def _anchor(sel, rows, r0, u, s, ms, bm, amp, k, ph, a0, f):
    """For the points sel of lines r0 + u s (point j of trial rows[j]), the field at
    its s: a0[j] = s[j] and f[j] = (field x, its slope along the line, field y, its
    slope), the terms summed first to last. The 2 T sines and cosines in one
    vectorized loop (twin.sincos)."""
    m, nt = sel.shape[0], amp.shape[2]
    arg = np.empty(m * 2 * nt)
    for h in range(m):
        j = sel[h]
        b = rows[j]
        qx = (1.0 + ms[b, 0]) * (r0[j, 0] + u[j, 0] * s[j]) + bm[b, 0]
        qy = (1.0 + ms[b, 1]) * (r0[j, 1] + u[j, 1] * s[j]) + bm[b, 1]
        for a in range(2):
            for t in range(nt):
                arg[(h * 2 + a) * nt + t] = k[b, a, t, 0] * qx + k[b, a, t, 1] * qy + ph[b, a, t]
    sn, cs = np.empty(arg.shape[0]), np.empty(arg.shape[0])
    sincos_into(arg, sn, cs)
    for h in range(m):
        j = sel[h]
        b = rows[j]
        a0[j] = s[j]
        dqx, dqy = (1.0 + ms[b, 0]) * u[j, 0], (1.0 + ms[b, 1]) * u[j, 1]
        for a in range(2):
            v, w = 0.0, 0.0
            for t in range(nt):
                o = (h * 2 + a) * nt + t
                x = amp[b, a, t] * sn[o]
                y = amp[b, a, t] * cs[o] * (k[b, a, t, 0] * dqx + k[b, a, t, 1] * dqy)
                if t == 0:
                    v, w = x, y
                else:
                    v += x
                    w += y
            f[j, 2 * a], f[j, 2 * a + 1] = v, w


@njit(cache=True)
def _reanchor(rows, r0, u, s, ms, bm, amp, k, ph, reach, a0, f):
    """Anchor afresh the points that travelled beyond the field's reach of their anchor."""
    far = np.empty(s.shape[0], np.int64)
    m = 0
    for j in range(s.shape[0]):
        if not (abs(s[j] - a0[j]) <= reach):
            far[m] = j
            m += 1
    if m:
        _anchor(far[:m], rows, r0, u, s, ms, bm, amp, k, ph, a0, f)


@njit(cache=True)
def _paths(rows, r0, u, s, ms, bm, gc, gs, tph, ta, tw, a0, f):
    """(N, 4) the path at s of each line r0 + u s, (px, py, dpx, dpy), with the
    field linear about its anchor (a0, f); the tooth's sines and cosines in one
    vectorized loop."""
    n = rows.shape[0]
    arg = np.empty(2 * n)
    for j in range(n):
        b = rows[j]
        arg[2 * j] = tw * (r0[j, 0] + u[j, 0] * s[j]) + tph[b, 0]
        arg[2 * j + 1] = tw * (r0[j, 1] + u[j, 1] * s[j]) + tph[b, 1]
    sn, cs = np.empty(2 * n), np.empty(2 * n)
    sincos_into(arg, sn, cs)
    out = np.empty((n, 4))
    for j in range(n):
        b = rows[j]
        ux, uy = u[j, 0], u[j, 1]
        ms1x, ms1y = 1.0 + ms[b, 0], 1.0 + ms[b, 1]
        dqx, dqy = ms1x * ux, ms1y * uy
        rx, ry = r0[j, 0] + ux * s[j], r0[j, 1] + uy * s[j]
        qx, qy = ms1x * rx + bm[b, 0], ms1y * ry + bm[b, 1]
        ds = s[j] - a0[j]
        out[j, 0] = gc[b] * qx - gs[b] * qy + f[j, 0] + f[j, 1] * ds + ta * sn[2 * j]
        out[j, 1] = gs[b] * qx + gc[b] * qy + f[j, 2] + f[j, 3] * ds + ta * sn[2 * j + 1]
        out[j, 2] = (gc[b] * dqx - gs[b] * dqy) + f[j, 1] + ta * tw * cs[2 * j] * ux
        out[j, 3] = (gs[b] * dqx + gc[b] * dqy) + f[j, 3] + ta * tw * cs[2 * j + 1] * uy
    return out


@njit(cache=True)
def path_at(ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, rows, r0, u, s0, s):
    """(N, 2) true positions and (N, 2) slopes at s (N,) of the N points on lines
    r0 + u s (N, 2) of trial rows (N,), anchored at s0 (N,) first."""
    n = rows.shape[0]
    a0, f = np.empty(n), np.empty((n, 4))
    _anchor(np.arange(n), rows, r0, u, s0, ms, bm, amp, k, ph, a0, f)
    _reanchor(rows, r0, u, s, ms, bm, amp, k, ph, reach, a0, f)
    pd = _paths(rows, r0, u, s, ms, bm, gc, gs, tph, ta, tw, a0, f)
    return pd[:, :2].copy(), pd[:, 2:].copy()


@njit(cache=True)
def _newton_all(circle, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, rows, r0, u, geo, s, steps):
    """N switches, switch j of trial rows[j] on the line r0 + u s: `steps` Newton steps
    from s on the exact path, the tool at (OX, OY) from the axis, against a circle
    (centre QX, QY, radius TARGET) or a line (normal N0, N1 through QX, QY, signed
    distance TARGET; the chord's SLOPE is the step where the path's vanishes); s
    stays in [0, LENGTH]. Returns the refined s (N,). The switches go BLOCK at a
    time (`_newton_block`), so a block's work stays in the cache through its steps."""
    n = rows.shape[0]
    out = np.empty(n)
    for lo in range(0, n, BLOCK):
        hi = min(lo + BLOCK, n)
        out[lo:hi] = _newton_block(circle, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, rows[lo:hi], r0[lo:hi],
                                   u[lo:hi], geo[lo:hi], s[lo:hi], steps)
    return out


@njit(cache=True)
def _newton_block(circle, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, rows, r0, u, geo, s, steps):
    """`_newton_all` of a block of switches, a step at a time for all of them, so
    each step's sines run as one vectorized loop."""
    n = rows.shape[0]
    s = s.copy()
    a0, f = np.empty(n), np.empty((n, 4))
    _anchor(np.arange(n), rows, r0, u, s, ms, bm, amp, k, ph, a0, f)
    for _ in range(steps):
        _reanchor(rows, r0, u, s, ms, bm, amp, k, ph, reach, a0, f)
        pd = _paths(rows, r0, u, s, ms, bm, gc, gs, tph, ta, tw, a0, f)
        for j in range(n):
            px, py, dpx, dpy = pd[j, 0], pd[j, 1], pd[j, 2], pd[j, 3]
            dx, dy = px + geo[j, OX] - geo[j, QX], py + geo[j, OY] - geo[j, QY]
            length, target = geo[j, LENGTH], geo[j, TARGET]
            if circle:
                dist = math.sqrt(dx * dx + dy * dy)
                fp = (dpx * dx + dpy * dy) / nmax(dist, 1e-12)
                if abs(fp) > 1e-6:
                    s[j] = s[j] - (dist - target) / fp
                s[j] = nclip(s[j], 0.0, length)
            else:
                n0, n1 = geo[j, N0], geo[j, N1]
                d = n0 * dpx + n1 * dpy
                if not abs(d) > 1e-12:
                    slope = geo[j, SLOPE]
                    d = slope if abs(slope) > 1e-12 else 1.0
                g = n0 * dx + n1 * dy
                s[j] = nclip(s[j] - (g - target) / d, 0.0, length)
    return s


@njit(cache=True)
def refine_lines(ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, rows, r0, u, length, off, nn, qq, target, slope,
                 sv, steps):
    """Newton on the exact path for N switches against lines (gathered by the caller:
    chords.refine_line): the tool's signed distance nn . (p_true(s) + off - qq)
    equals `target`, from the chord's solution sv; `slope` (the chord's) is the
    step where the path's vanishes."""
    n = rows.shape[0]
    geo = np.empty((n, GEO_COLUMNS))
    for j in range(n):
        _set_geo(geo, j, length[j], off[j, 0], off[j, 1], nn[j, 0], nn[j, 1], qq[j, 0], qq[j, 1], target[j], slope[j])
    return _newton_all(False, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, rows, r0, u, geo, sv, steps)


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
    target; n unused). The switches are gathered here (`_newton_all`'s rows), not
    as numpy temporaries, and scattered back."""
    bb, cc, gg, ee = np.nonzero(mask)  # in C order, as the batch runs
    m = bb.shape[0]
    lr0, lu, geo, sv = np.empty((m, 2)), np.empty((m, 2)), np.empty((m, GEO_COLUMNS)), np.empty(m)
    for j in range(m):
        b, c, g, e = bb[j], cc[j], gg[j], ee[j]
        lr0[j, 0], lr0[j, 1], lu[j, 0], lu[j, 1] = r0[b, c, 0], r0[b, c, 1], u[b, c, 0], u[b, c, 1]
        n0, n1 = n[b, g, 0], n[b, g, 1]
        slope = n0 * w[b, c, 0] + n1 * w[b, c, 1]  # the chord's (chords.dot2's sum)
        _set_geo(geo, j, length[b, c], off[b, 0], off[b, 1], n0, n1, q[b, g, 0], q[b, g, 1], target[b, c, g, e],
                 slope)
        sv[j] = s[b, c, g, e]
    done = _newton_all(circle, ms, bm, gc, gs, tph, ta, tw, amp, k, ph, reach, bb, lr0, lu, geo, sv, steps)
    out = s.copy()
    for j in range(m):
        out[bb[j], cc[j], gg[j], ee[j]] = done[j]
    return out
