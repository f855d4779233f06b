"""A vertical move's beam switches, in closed form (twin-physics section 3).

Moving in z, a tool's axis stands still at signed distance g from each beam's
line; what changes is its section at beam height (flat tip, 45 deg chamfer).
The beam breaks when the tip descends past the height at which the section's
reach first meets the break level |g| + hyst/2 (less the pending level noise),
and makes when the tip rises past the height at which it leaves the make level
|g| - hyst/2. At most one switch per beam in a vertical move.

Two compiled kernels, per trial and beam, with a held prism's own switch height
(twin.prism.vertical_switch, vertex by vertex) put in between them: the levels,
then the switches. They do the arithmetic the numpy code did, in its order (the
same bits); the interactive cell and a campaign call the same kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .compiled import nclip, nmax


@njit(cache=True)
def vertical_levels(n, q, p, pend, half_hyst, rad, cham):
    """For the axis at p (B, 2) and beams of normal n through q (B, 3, 2): its signed
    distance g (B, 3); the levels (B, 3, 2) at which the beam breaks (|g| + hyst/2)
    and makes (|g| - hyst/2), less the pending noise `pend` (B, 3); and, for a
    cylinder of radius `rad` with a tip chamfer `cham` (B,), the height above its tip
    at which its section meets each level (B, 3, 2) and whether it ever does."""
    nb = p.shape[0]
    g_signed, level = np.empty((nb, 3)), np.empty((nb, 3, 2))
    h_sw, reach = np.empty((nb, 3, 2)), np.empty((nb, 3, 2), dtype=np.bool_)
    for b in range(nb):
        flat = rad[b] - cham[b]  # the section's radius above the chamfer
        for i in range(3):
            g = n[b, i, 0] * (p[b, 0] - q[b, i, 0]) + n[b, i, 1] * (p[b, 1] - q[b, i, 1])
            g_signed[b, i] = g
            level[b, i, 0] = (abs(g) + half_hyst) - pend[b, i]
            level[b, i, 1] = (abs(g) - half_hyst) - pend[b, i]
            for k in range(2):
                lv = level[b, i, k]
                h_sw[b, i, k] = 0.0 if lv <= flat else lv - flat
                reach[b, i, k] = lv < rad[b]
    return g_signed, level, h_sw, reach


@njit(cache=True)
def vertical_switches(h_sw, reach, h0, h1, blocked0, length, fresh, pend):
    """The switches of a vertical move whose tip goes from h0 to h1 (B,) below the
    beams (heights of beam above tip): a break where the tip descends past h_sw[..., 0]
    (B, 3, 2) of an unbroken beam the section reaches; a make where it rises past
    h_sw[..., 1] of a broken one, or at once where it no longer reaches the make
    level. Returns (s (B, 3, 2) along the move, clipped to `length` (B,); valid;
    whether each beam is broken at the end (B, 3); the pending noise there, the
    level drawn afresh at a switch (`fresh` (B, 3, 2)), else `pend`)."""
    nb = h0.shape[0]
    s, valid = np.empty((nb, 3, 2)), np.empty((nb, 3, 2), dtype=np.bool_)
    ends, noise_end = np.empty((nb, 3), dtype=np.bool_), np.empty((nb, 3))
    for b in range(nb):
        down = h1[b] > h0[b]  # the tip descends: the section at beam height grows
        for i in range(3):
            hb, hm, was = h_sw[b, i, 0], h_sw[b, i, 1], blocked0[b, i]
            vb = not was and down and reach[b, i, 0] and h0[b] < hb and h1[b] >= hb
            vm = was and not down and (h1[b] < hm or not reach[b, i, 1])
            s[b, i, 0] = nclip(hb - h0[b], 0.0, length[b])
            s[b, i, 1] = nclip(nmax(h0[b] - hm, 0.0), 0.0, length[b])
            valid[b, i, 0], valid[b, i, 1] = vb, vm
            ends[b, i] = (was or vb) and not vm
            noise_end[b, i] = fresh[b, i, 1] if vm else (fresh[b, i, 0] if vb else pend[b, i])
    return s, valid, ends, noise_end
