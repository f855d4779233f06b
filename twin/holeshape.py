"""The shape of a hole as the sniffer's spot sees it (twin-physics sections 3 and
8): where along a chord the spot's reading flips, in closed form, and the Newton
steps on the exact path from there.

A round hole flips at distance r_eff from its axis (the chord meets a circle: a
quadratic). A polygonal hole (a prism's: the peg's section grown by half the
clearance, turned with its plate) flips on its level set: its signed distance
max_e (n_e . (p - c) - d_e) crossing the level, with every edge moved by that
level (mitred), so along a chord it is the largest of E linear functions and
the crossings are the ends of an interval (every edge's half-plane cut at once).
Levels are given as r = r_eff + level noise and hysteresis: `r_eff` is the round
hole's radius at which half the spot is over it, and 0 for a polygon (the spot
flips as it crosses a straight edge; near a corner the half-spot rule is not
modelled, a gap of at most the spot's radius, 0.1 mm, along the diagonal).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import truepath
from .chords import Chord, dot2, refine_line
from .comparator import entered, left, step
from .compiled import nmax
from .model import CellModel
from .polygon import edge_normals, edge_offsets, rotate
from .truepath import path_args, refine_circle_switches
from .truth import CellTruth


@njit(cache=True, inline="always", error_model="numpy")
def _enter1(A, beta, C, r_in):
    """Path coordinate at which a chord (|p0 + w s - c|^2 = A s^2 + 2 beta s + C)
    first comes within r_in of a hole axis while nearing it (beta < 0): 0 if it
    starts within r_in and nearing, inf if never. A spot within r_in but receding
    does not enter (the comparator switches with the signal's direction)."""
    disc = beta * beta - A * (C - r_in * r_in)
    first = (-beta - math.sqrt(disc)) / A if disc > 0 else np.inf
    outside = C > r_in * r_in
    if beta < 0 and not outside:
        return 0.0
    return first if beta < 0 and outside and first >= 0 else np.inf


@njit(cache=True, inline="always", error_model="numpy")
def _leave1(A, beta, C, r_out):
    """(s, turned): the path coordinate at which a chord first recedes through
    r_out from a hole axis (0 if it starts beyond r_out and receding). A chord
    that never comes within r_out (levels crossed by noise) leaves where it
    turns away (`turned`: no level crossing to refine)."""
    disc = beta * beta - A * (C - r_out * r_out)
    turned = disc <= 0 and A > 0
    if not A > 0:
        s_out = np.inf
    elif disc > 0:
        s_out = (-beta + math.sqrt(disc)) / A
    else:
        s_out = nmax(-beta / A, 0.0)
    if beta > 0 and C >= r_out * r_out:
        return 0.0, False
    return s_out, turned


@njit(cache=True, error_model="numpy")
def _enter_flat(A, beta, C, r_in):
    out = np.empty(A.shape[0])
    for i in range(A.shape[0]):
        out[i] = _enter1(A[i], beta[i], C[i], r_in[i])
    return out


def _round_enter_at(A, beta, C, r_in):
    """`_enter1` over arrays (broadcast together)."""
    A, beta, C, r_in = (np.ascontiguousarray(x, dtype=float) for x in np.broadcast_arrays(A, beta, C, r_in))
    return _enter_flat(A.ravel(), beta.ravel(), C.ravel(), r_in.ravel()).reshape(A.shape)


@njit(cache=True, error_model="numpy")
def _round_switches(p0, w, length, holes, r_eff, half_hyst, hole0, noise0, in_range, fresh):
    """The spot's comparator against H round holes (centres holes (B, H, 2)) along
    K consecutive chords (tool at p0 + w s, (B, K, 2); see chords.Chord), per
    trial: enter level r_eff - half_hyst + pending noise, leave level
    r_eff + half_hyst + its noise (twin.comparator). numpy's arithmetic in its
    order: the same bits as the numpy loop polygons use. Returns (s (B, K, H, 2),
    valid, level, turned (B, K, H), hole at each chord's end (B, K), pending
    noise there (B, K, H))."""
    b, k = length.shape
    h = holes.shape[1]
    out_s, out_v, rho = np.zeros((b, k, h, 2)), np.zeros((b, k, h, 2), np.bool_), np.zeros((b, k, h, 2))
    turned, ends, noise_end = np.zeros((b, k, h), np.bool_), np.empty((b, k), np.int64), np.empty((b, k, h))
    pend = np.empty(h)
    for i in range(b):
        ok = in_range[i]
        state = hole0[i] if ok else -1
        for c in range(h):
            pend[c] = noise0[i, c]
        for j in range(k):
            L, w0, w1 = length[i, j], w[i, j, 0], w[i, j, 1]
            A = w0 * w0 + w1 * w1
            now = -1
            for c in range(h):
                d0, d1 = p0[i, j, 0] - holes[i, c, 0], p0[i, j, 1] - holes[i, c, 1]
                beta, C = w0 * d0 + w1 * d1, d0 * d0 + d1 * d1
                inside = state == c
                f_in, f_out = fresh[i, j, c, 0], fresh[i, j, c, 1]
                r_in = r_eff - half_hyst + pend[c]
                s_in = _enter1(A, beta, C, r_in)
                came_in = entered(ok, inside, s_in, L)
                r_out = r_eff + half_hyst + (f_in if came_in else pend[c])
                s_out, tu = _leave1(A, beta, C, r_out)
                went, pend[c], in_now = left(ok, inside, came_in, s_in, s_out, L, f_in, f_out, pend[c])
                if in_now and now < 0:
                    now = c
                out_s[i, j, c, 0], out_s[i, j, c, 1] = s_in, s_out
                out_v[i, j, c, 0], out_v[i, j, c, 1] = came_in, went
                rho[i, j, c, 0], rho[i, j, c, 1] = r_in, r_out
                turned[i, j, c] = tu
                noise_end[i, j, c] = pend[c]
            state = now
            ends[i, j] = state
    return out_s, out_v, rho, turned, ends, noise_end


def _polygon_switches(shape, ch, holes, hole0, noise0, in_range, half_hyst, fresh):
    """`_round_switches` for a polygonal hole, whose enter and leave are numpy over its edges."""
    b, k = ch.length.shape
    h = holes.shape[2]
    terms = shape.terms(ch, holes)
    idx = np.arange(h)
    out_s = np.zeros((b, k, h, 2))
    out_v = np.zeros((b, k, h, 2), dtype=bool)
    rho = np.zeros((b, k, h, 2))
    turned = np.zeros((b, k, h), dtype=bool)
    ends = np.empty((b, k), dtype=int)
    noise_end = np.empty((b, k, h))
    state, pend = np.where(in_range, hole0, -1), noise0.copy()
    ok = in_range[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(k):
            L = ch.length[:, j, None]
            inside = state[:, None] == idx[None]  # (B, H)

            def enter(pend, j=j):
                r_in = shape.r_eff - half_hyst + pend
                return shape.enter_at(terms, j, r_in), r_in

            def leave(noise, j=j):
                r_out = shape.r_eff + half_hyst + noise
                s_out, turned[:, j] = shape.leave_at(terms, j, r_out)
                return s_out, r_out

            s_in, s_out, ve, vl, r_in, r_out, pend, now_in = step(
                inside, pend, fresh[:, j, :, 0], fresh[:, j, :, 1], enter, leave, L, ok)
            out_s[:, j, :, 0], out_s[:, j, :, 1] = s_in, s_out
            out_v[:, j, :, 0], out_v[:, j, :, 1] = ve, vl
            rho[:, j, :, 0], rho[:, j, :, 1] = r_in, r_out
            state = np.where(now_in.any(axis=1), np.argmax(now_in, axis=1), -1)
            ends[:, j], noise_end[:, j] = state, pend
    return out_s, out_v, rho, turned, ends, noise_end


def _round_terms(ch: Chord, holes: np.ndarray):
    d = ch.p0[:, :, None, :] - holes  # (B, K, H, 2)
    w = ch.w[:, :, None, :]
    return dot2(w, w), dot2(w, d), dot2(d, d)


def _round_refine(truth, module, offset, ch, holes, s, rho, mask):
    """Newton on the exact path at the switches that happened: |p_true(s) - c| = rho."""
    return refine_circle_switches(*path_args(truth, module), ch.r0, ch.u, ch.length, ch.w, offset, holes[:, 0], rho,
                                  s, mask, truepath.NEWTON_STEPS)


@njit(cache=True)
def _round_distance(p, holes):
    """(B, H) |p - hole| of points p (B, 2) from the holes (B, H, 2): np.linalg.norm's
    very sum (dx dx + dy dy, then the root), without its temporaries."""
    b, nh = holes.shape[0], holes.shape[1]
    out = np.empty((b, nh))
    for i in range(b):
        for j in range(nh):
            dx, dy = p[i, 0] - holes[i, j, 0], p[i, 1] - holes[i, j, 1]
            out[i, j] = np.sqrt(dx * dx + dy * dy)
    return out


class RoundHole:
    """A round hole: the spot flips at r_eff from its axis."""

    def __init__(self, r_eff: float):
        self.r_eff = r_eff
        self.reach = r_eff  # how far from its centre a spot can read it

    def distance(self, p: np.ndarray, holes: np.ndarray) -> np.ndarray:
        """(B, H) the spot's distance at p (B, 2) (to compare with r = r_eff + level)."""
        return _round_distance(np.ascontiguousarray(p, dtype=float), holes)

    def terms(self, ch: Chord, holes: np.ndarray):
        return _round_terms(ch, holes)

    def enter_all(self, terms, r_in):
        return _round_enter_at(*terms, r_in)

    def switches(self, ch: Chord, holes: np.ndarray, hole0, noise0, in_range, half_hyst: float, fresh):
        """The comparator along the chords (holes (B, 1, H, 2)): see `_round_switches`."""
        return _round_switches(ch.p0, ch.w, ch.length, holes[:, 0], float(self.r_eff), half_hyst, hole0, noise0,
                               in_range, fresh)

    def refine(self, truth, module, offset, ch, holes, s, rho, mask):
        return _round_refine(truth, module, offset, ch, holes, s, rho, mask)


class PolygonHole:
    """A polygonal hole of section `vertices` (V, 2) (the level set the spot flips
    on), turned by `angle` (B,) rad, centred on the truth's hole centres."""

    r_eff = 0.0

    def __init__(self, vertices: np.ndarray, angle: np.ndarray):
        self.n = rotate(edge_normals(vertices), angle)  # (B, E, 2)
        self.d = edge_offsets(vertices)  # (E,)
        self.reach = float(np.max(np.linalg.norm(vertices, axis=1)))

    def distance(self, p: np.ndarray, holes: np.ndarray) -> np.ndarray:
        """(B, H) the spot's signed distance from the walls (negative inside)."""
        rel = p[:, None, None, :] - holes[:, :, None, :]  # (B, H, 1, 2)
        return np.max(dot2(self.n[:, None], rel) - self.d, axis=-1)

    def terms(self, ch: Chord, holes: np.ndarray):
        """Each edge's signed distance along each chord: alpha + beta s, (B, K, H, E) each."""
        n = self.n[:, None, None]  # (B, 1, 1, E, 2)
        rel = ch.p0[:, :, None, None, :] - holes[:, :, :, None, :]  # (B, K, H, 1, 2)
        alpha = dot2(n, rel) - self.d
        return alpha, np.broadcast_to(dot2(n, ch.w[:, :, None, None, :]), alpha.shape)

    @staticmethod
    def _interval(alpha, beta, level):
        """The chord's interval (lo, hi) inside the level set, and whether it is empty."""
        lv = np.asarray(level)[..., None]
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = (lv - alpha) / beta
        lo = np.max(np.where(beta < 0, bound, -np.inf), axis=-1)
        hi = np.min(np.where(beta > 0, bound, np.inf), axis=-1)
        blocked = np.any((beta == 0) & (alpha >= lv), axis=-1)
        return lo, hi, blocked | ~(lo < hi)

    @staticmethod
    def _at_start(alpha, beta):
        """The signed distance at s = 0 and its slope there (the edge that is farthest out)."""
        e = np.argmax(alpha, axis=-1)[..., None]
        return np.take_along_axis(alpha, e, -1)[..., 0], np.take_along_axis(beta, e, -1)[..., 0]

    def _enter(self, alpha, beta, r_in):
        lo, _, empty = self._interval(alpha, beta, r_in)
        sd0, slope0 = self._at_start(alpha, beta)
        inside = sd0 < r_in
        return np.where(inside & (slope0 < 0), 0.0, np.where(~inside & ~empty & (lo >= 0), lo, np.inf))

    def enter_at(self, terms, j, r_in):
        return self._enter(terms[0][:, j], terms[1][:, j], r_in)

    def switches(self, ch: Chord, holes: np.ndarray, hole0, noise0, in_range, half_hyst: float, fresh):
        """The comparator along the chords: see `_round_switches`."""
        return _polygon_switches(self, ch, holes, hole0, noise0, in_range, half_hyst, fresh)

    def enter_all(self, terms, r_in):
        return self._enter(terms[0], terms[1], r_in)

    def leave_at(self, terms, j, r_out):
        """(s, turned) as for a round hole: 0 if beyond the level and receding; where the
        level set is never reached, where the chord turns away (its nearest point)."""
        alpha, beta = terms[0][:, j], terms[1][:, j]
        _, hi, empty = self._interval(alpha, beta, r_out)
        sd0, slope0 = self._at_start(alpha, beta)
        at_once = (sd0 >= r_out) & (slope0 > 0)
        # the nearest point: where the largest edge distance is least, at a pair's crossing
        with np.errstate(divide="ignore", invalid="ignore"):
            cross = (alpha[..., None, :] - alpha[..., :, None]) / (beta[..., :, None] - beta[..., None, :])
        pairs = np.where(np.isfinite(cross) & (cross > 0), cross, 0.0).reshape(alpha.shape[:-1] + (-1,))
        cand = np.concatenate([np.zeros(alpha.shape[:-1] + (1,)), pairs], axis=-1)
        sd = np.max(alpha[..., None, :] + beta[..., None, :] * cand[..., :, None], axis=-1)
        nearest = np.take_along_axis(cand, np.argmin(sd, axis=-1)[..., None], -1)[..., 0]
        s_out = np.where(empty, nearest, hi)
        return np.where(at_once, 0.0, s_out), empty & ~at_once

    def refine(self, truth, module, offset, ch, holes, s, rho, mask):
        """Newton on the exact path against the edge the switch crossed."""
        ib, ik, ih, ie = np.nonzero(mask)
        alpha, beta = self.terms(ch, holes)
        a, b = alpha[ib, ik, ih], beta[ib, ik, ih]  # (N, E)
        sv = s[ib, ik, ih, ie]
        e = np.argmax(a + b * sv[:, None], axis=-1)  # the edge the chord's solution lies on
        rows = np.arange(len(ib))
        nn = self.n[ib, e]
        qq = holes[ib, 0, ih] + nn * self.d[e][:, None]  # a point on that edge's line
        out = s.copy()
        out[ib, ik, ih, ie] = refine_line(truth, module, offset, ch, ib, ik, nn, qq, rho[ib, ik, ih, ie],
                                          b[rows, e], sv)
        return out


def hole_shape(model: CellModel, truth: CellTruth) -> RoundHole | PolygonHole:
    """The shape the sniffer sees for this model's holes (of these cells)."""
    if model.polygon:
        return PolygonHole(model.sniff_poly_mm, truth.plate_rot)
    return RoundHole(model.hole_r_eff_mm)
