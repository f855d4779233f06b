"""Sensor switching events computed from geometry, never by time stepping.

For each straight xy segment the true tool path is the reported line mapped
through `truth.true_xy`. On the chord between the true end points the distance
to a beam line is linear in the path coordinate s and the distance to a hole
axis is the root of a quadratic, so each switching point has a closed form;
a few Newton steps on the exact (tooth- and field-bent) path then take it to
well below 0.001 um. Hysteresis sets the switching level, edge noise and the
module's pass jitter perturb it, and the trapezoidal profile maps s to time.

Hysteresis is the comparator's, in the direction of the signal: a beam breaks
only while the penetration rises through its break level and remakes only
while it falls through its make level (the sniffer: enters only while the
spot nears the hole axis, leaves only while it recedes). So a sensor never
switches back at the edge where it just switched, and every switch's level
noise is an independent draw: nothing is clamped, shrunk or correlated.

Shapes: B trials, K segments per trial (K = 1 for an ordinary move), E events.
Distances in mm.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from . import truepath
from .chords import Chord
from .comparator import entered, left
from .holeshape import RoundHole
from .truepath import path_args, refine_line_switches
from .truth import CellTruth, beam_normals

#: a switch level crossed by less than this at a segment's start is taken as touched, not
#: crossed (a module that stopped exactly on a level, up to rounding), mm
TOUCH = 1e-9


def level_noise(rng: np.random.Generator, shape, sigma: float) -> np.ndarray:
    """Switching-level noise: the sensor's edge noise and the module's jitter
    projected on the switching normal (an isotropic Gaussian projects to one of
    the same sigma), added in quadrature into `sigma`."""
    x = rng.standard_normal(shape)
    x *= sigma  # in place: the same products, without a second array
    return x


class _Solved:
    """The exact switch points of a set of hits, solved on first use: all of them
    (`s`), or one sensor group's alone (`solved(g)`: a reading of one beam does
    not refine the others'). Every switch is its own Newton solve, so a group
    solved alone has the very numbers the whole solve gives it."""

    @cached_property
    def s(self) -> np.ndarray:
        """(B, K, G, 2) path coordinate of each switch on the exact path, mm."""
        return self.raw if self.solve is None else self.solve(self.raw, None)

    def solved(self, g: int | None = None) -> np.ndarray:
        """`s`, or (g given) its group g alone, (B, K, 2)."""
        if g is None:
            return self.s
        if self.solve is None or "s" in self.__dict__:
            return self.s[:, :, g]
        if g not in self.groups:
            self.groups[g] = self.solve(self.raw, g)[:, :, g]
        return self.groups[g]


def _in_group(mask: np.ndarray, g: int | None) -> np.ndarray:
    """mask (B, K, G, 2) restricted to group g (None: all)."""
    return mask if g is None else mask & (np.arange(mask.shape[2]) == g)[:, None]


@dataclass(frozen=True)
class BeamHits(_Solved):
    """Events of one tool against the three beams over (B, K) segments.
    Axis -1 of s/valid is (break, make)."""

    raw: np.ndarray  # (B, K, 3, 2) path coordinate of each switch on the chord (closed form), mm
    valid: np.ndarray  # (B, K, 3, 2) bool
    blocked_end: np.ndarray  # (B, K, 3) bool, tool blocks the beam at the segment's end
    noise_end: np.ndarray  # (B, K, 3) pending level noise after each segment
    after: np.ndarray  # (B, K, 3, 2) the pending noise each switch leaves behind
    #: (raw, group or None) -> the switch points with that group's (all) taken to the exact path
    solve: Callable[[np.ndarray, int | None], np.ndarray] | None = field(default=None, repr=False, compare=False)
    groups: dict = field(default_factory=dict, repr=False, compare=False)  # solved(g)'s


def beam_events(truth: CellTruth, module: int, offset: np.ndarray, ch: Chord, rad: np.ndarray,
                blocked0: np.ndarray, noise0: np.ndarray, half_hyst: float, sigma: float,
                rng: np.random.Generator) -> BeamHits:
    """Break/make events of a cylinder of radius `rad` (B,) at beam height
    (rad <= 0: the tool does not reach the beams) moving along chords `ch`; or,
    `rad` (B, 3, 2), of a part that reaches that far towards each beam's line from
    either side (a prism: see twin.prism; side 0 is its reach with its axis on the
    +n side of the line).
    `blocked0` (B, 3) is the tool's blocking state at the start of segment 0 and
    `noise0` (B, 3) the noise of the level at which it next switches (drawn at
    the previous switch, so a sensor at rest never chatters); with K > 1 the
    segments are consecutive. A straight pass has at most a break then a make."""
    b, k = ch.length.shape
    n = beam_normals(truth)  # (B, 3, 2)
    if rad.ndim == 1:  # a cylinder: the same radius towards every beam, from either side
        reach = np.broadcast_to((rad > 0)[:, None], (b, 3))
        rad = np.broadcast_to(rad[:, None, None], (b, 3, 2))
    else:
        reach = rad[..., 0] > 0
    fresh = level_noise(rng, (b, k, 3, 2), sigma)
    out_s, out_v, target, ends, noise_end = _beam_switches(
        n, truth.beam_point, ch.p0, ch.w, ch.length, np.ascontiguousarray(rad, dtype=float),
        np.ascontiguousarray(reach), blocked0, noise0, fresh, half_hyst)
    after = fresh  # the pending noise each switch leaves: the level drawn for the next one
    s = np.where(out_v, out_s, 0.0)
    refine = out_v & (s > 0)
    solve = None
    if refine.any():  # taken to the exact path only when a reading is read (see hits.Latched)
        def solve(s0, g):
            return _refine_beam(truth, module, offset, ch, n, s0, target, _in_group(refine, g))
    return BeamHits(s, out_v, ends, noise_end, after, solve)


@njit(cache=True)
def _beam_switches(n, q, p0, w, length, rad, reach, blocked0, noise0, fresh, half_hyst):
    """The comparator of each beam along K consecutive chords (B, K), per trial:
    the tool's signed distance from beam i (normal n, through q) is g0 + gs s,
    g0 = n . (p0 - q), gs = n . w (see chords.Chord). A break when |g|
    falls through its level while moving towards the line (the reach on the side
    the axis is: rad[..., 0] for g > 0), a make when it rises through its level
    on the far side (the reach on the side it moves to); a tool out of the beam
    plane (not `reach`) that held a beam makes it at once. numpy's arithmetic in
    numpy's order (np.where's selected branch): the same bits. Returns (s,
    valid, level, blocking at each chord's end, pending noise there)."""
    nb, nk = length.shape
    out_s, out_v = np.zeros((nb, nk, 3, 2)), np.zeros((nb, nk, 3, 2), dtype=np.bool_)
    target = np.zeros((nb, nk, 3, 2))
    ends, noise_end = np.empty((nb, nk, 3), dtype=np.bool_), np.empty((nb, nk, 3))
    for b in range(nb):
        for i in range(3):
            state, pend = blocked0[b, i], noise0[b, i]
            for j in range(nk):
                g = n[b, i, 0] * (p0[b, j, 0] - q[b, i, 0]) + n[b, i, 1] * (p0[b, j, 1] - q[b, i, 1])
                v = n[b, i, 0] * w[b, j, 0] + n[b, i, 1] * w[b, j, 1]
                L = length[b, j]
                f_in, f_out = fresh[b, j, i, 0], fresh[b, j, i, 1]
                ok = reach[b, i]
                # the break: |g| falling through its level (moving towards the line)
                lb = (rad[b, i, 0] if g > 0 else rad[b, i, 1]) - half_hyst + pend
                if g * v < 0:
                    s_b = (_sign(g) * lb - g) / v if abs(g) > lb else 0.0
                else:
                    s_b = np.inf
                vb = entered(ok, state, s_b, L)
                # the make: |g| rising through its level, on the far side
                lm = (rad[b, i, 0] if v > 0 else rad[b, i, 1]) + half_hyst + (f_in if vb else pend)
                if state and g * v > 0 and abs(g) >= lm:
                    s_m = 0.0
                else:
                    s_m = (_sign(v) * lm - g) / v if v != 0 else np.inf
                vm, pend, now = left(ok, state, vb, s_b, s_m, L, f_in, f_out, pend)
                if not ok and state:  # tool lifted out of the beam plane: made at once
                    vm, s_m, pend = True, 0.0, f_out
                state = now and ok
                out_s[b, j, i, 0], out_s[b, j, i, 1] = s_b, s_m
                out_v[b, j, i, 0], out_v[b, j, i, 1] = vb, vm
                target[b, j, i, 0], target[b, j, i, 1] = _sign(g) * lb, _sign(v) * lm
                ends[b, j, i], noise_end[b, j, i] = state, pend
    return out_s, out_v, target, ends, noise_end


@njit(cache=True, inline="always")
def _sign(x):
    """np.sign on a float (0.0 for either zero, NaN for NaN)."""
    if x > 0:
        return 1.0
    if x < 0:
        return -1.0
    return x if x != x else 0.0


def _refine_beam(truth, module, offset, ch, n, s, target, mask):
    """Newton on the exact path, only at the switches that happened: g_true(s)
    equals the level crossed (twin.truepath); n (B, 3, 2) the beams' normals."""
    return refine_line_switches(*path_args(truth, module), ch.r0, ch.u, ch.length, ch.w, offset, n,
                                truth.beam_point, target, s, mask, truepath.NEWTON_STEPS)


@dataclass(frozen=True)
class SniffHits(_Solved):
    """Sniffer events over (B, K) segments; axis -1 is (enter, leave); axis -2 the hole."""

    raw: np.ndarray  # (B, K, H, 2) switch points on the chord (closed form), mm
    valid: np.ndarray  # (B, K, H, 2)
    hole_end: np.ndarray  # (B, K) hole index the spot is in at each segment's end, -1 surface
    noise_end: np.ndarray  # (B, K, H) pending level noise per hole after each segment
    after: np.ndarray  # (B, K, H, 2) the pending noise each switch leaves behind
    solve: Callable[[np.ndarray, int | None], np.ndarray] | None = field(default=None, repr=False, compare=False)
    groups: dict = field(default_factory=dict, repr=False, compare=False)


def first_entry(truth: CellTruth, module: int, offset: np.ndarray, ch: Chord, r_eff,
                noise0: np.ndarray, half_hyst: float, sigma: float, rng: np.random.Generator):
    """The first HOLE reading along K consecutive chords that start on the
    surface (a search): until that switch nothing changes, so every chord is
    solved at once. Returns (found (B,), chord index, hole, s, pending noise
    after the switch), each (B,)."""
    b, k = ch.length.shape
    holes = truth.holes[:, None]
    shape = _shape(r_eff)
    with np.errstate(invalid="ignore", divide="ignore"):
        s_in = shape.enter_all(shape.terms(ch, holes), shape.r_eff - half_hyst + noise0[:, None, :])
    s_in = np.where((s_in >= 0) & (s_in <= ch.length[..., None]), s_in, np.inf)
    flat = s_in.reshape(b, -1)
    # first chord with an entry, then the earliest hole along it
    per_k = s_in.min(axis=2)
    found = np.isfinite(per_k).any(axis=1)
    kk = np.argmax(np.isfinite(per_k), axis=1)
    rows = np.arange(b)
    hh = np.argmin(s_in[rows, kk], axis=1)
    sv = flat[rows, kk * s_in.shape[2] + hh]
    mask = np.zeros(s_in.shape + (2,), dtype=bool)
    mask[rows[found], kk[found], hh[found], 0] = True
    sfull = np.zeros(s_in.shape + (2,))
    sfull[rows, kk, hh, 0] = np.where(found, sv, 0.0)
    rho = np.zeros(s_in.shape + (2,))
    rho[rows, kk, hh, 0] = shape.r_eff - half_hyst + noise0[rows, hh]
    mask &= sfull > 0
    if mask.any():
        sfull = shape.refine(truth, module, offset, ch, holes, sfull, rho, mask)
    after = level_noise(rng, b, sigma)  # the leave level, drawn afresh at the enter
    return found, kk, hh, sfull[rows, kk, hh, 0], after


@njit(cache=True)
def spot_reading(d, hole0, noise, ok, r_eff, half_hyst, fresh):
    """The spot at rest, per trial: the first hole whose level its distance d (B, H)
    is within (the hole it was in, hole0 (B,), while d < r_eff + half_hyst + its
    noise; another once d <= r_eff - half_hyst + its noise), -1 for the surface
    or out of range (not ok); a level crossed takes the next noise from fresh
    (B, H). Returns (hole (B,), pending noise (B, H)). numpy's order: the same bits."""
    b, h = d.shape
    hole, out = np.empty(b, np.int64), np.empty((b, h))
    for i in range(b):
        first = -1
        for j in range(h):
            was = hole0[i] == j
            level = r_eff + (half_hyst if was else -half_hyst) + noise[i, j]
            now = ok[i] and ((d[i, j] < level) if was else (d[i, j] <= level))
            if now and first < 0:
                first = j
            out[i, j] = fresh[i, j] if now != was else noise[i, j]
        hole[i] = first
    return hole, out


def _shape(r_eff):
    """A hole shape (twin.holeshape), or a round hole's r_eff (mm)."""
    return RoundHole(r_eff) if np.isscalar(r_eff) else r_eff


def sniff_events(truth: CellTruth, module: int, offset: np.ndarray, ch: Chord, r_eff,
                 hole0: np.ndarray, noise0: np.ndarray, in_range: np.ndarray, half_hyst: float,
                 sigma: float, rng: np.random.Generator) -> SniffHits:
    """HOLE/SURFACE events of the reflective sniffer's spot along chords `ch`.
    `hole0` (B,) is the hole the spot is in at the start (-1 surface), `noise0`
    (B, H) the pending level noise per hole, `in_range` (B,) whether the sniffer
    is at its standoff (else it reads nothing). Per hole and straight segment
    there is at most an enter then a leave. `r_eff`: a round hole's radius at
    which the reading flips, mm, or a hole shape (twin.holeshape)."""
    b, k = ch.length.shape
    holes = truth.holes[:, None]  # (B, 1, H, 2)
    shape = _shape(r_eff)
    fresh = level_noise(rng, (b, k, holes.shape[2], 2), sigma)  # the pending noise each switch leaves behind
    out_s, out_v, rho, turned, ends, noise_end = shape.switches(ch, holes, hole0, noise0, in_range, half_hyst, fresh)
    s = np.where(out_v, out_s, 0.0)
    refine = out_v & (s > 0)
    refine[..., 1] &= ~turned
    solve = None
    if refine.any():
        def solve(s0, g):
            return shape.refine(truth, module, offset, ch, holes, s0, rho, _in_group(refine, g))
    return SniffHits(s, out_v, ends, noise_end, fresh, solve)
