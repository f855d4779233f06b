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

import numpy as np

from . import truepath
from .chords import Chord, dot2, refine_line
from .model import CellModel
from .polygon import edge_normals, edge_offsets, rotate
from .truepath import path_args, refine_circle_switches
from .truth import CellTruth


def _round_enter_at(A, beta, C, r_in):
    """Path coordinate at which a chord first comes within r_in of a hole axis
    while nearing it (beta < 0): 0 if it starts within r_in and nearing, inf if
    never. A spot within r_in but receding does not enter (the comparator
    switches with the signal's direction)."""
    disc = beta**2 - A * (C - r_in**2)
    nearing = beta < 0
    first = np.where(disc > 0, (-beta - np.sqrt(np.maximum(disc, 0))) / A, np.inf)
    outside = C > r_in**2
    return np.where(nearing & ~outside, 0.0, np.where(nearing & outside & (first >= 0), first, np.inf))


def _round_leave_at(A, beta, C, r_out):
    """(s, turned): the path coordinate at which a chord first recedes through
    r_out from a hole axis (0 if it starts beyond r_out and receding). A chord
    that never comes within r_out (levels crossed by noise) leaves where it
    turns away (`turned`: no level crossing to refine)."""
    disc = beta**2 - A * (C - r_out**2)
    turned = (disc <= 0) & (A > 0)
    s_out = np.where(disc > 0, (-beta + np.sqrt(np.maximum(disc, 0))) / A,
                     np.maximum(-beta / np.where(A > 0, A, 1.0), 0.0))
    s_out = np.where(A > 0, s_out, np.inf)
    at_once = (beta > 0) & (C >= r_out**2)
    return np.where(at_once, 0.0, s_out), turned & ~at_once


def _round_terms(ch: Chord, holes: np.ndarray):
    d = ch.p0[:, :, None, :] - holes  # (B, K, H, 2)
    w = ch.w[:, :, None, :]
    return dot2(w, w), dot2(w, d), dot2(d, d)


def _round_refine(truth, module, offset, ch, holes, s, rho, mask):
    """Newton on the exact path at the switches that happened: |p_true(s) - c| = rho."""
    return refine_circle_switches(*path_args(truth, module), ch.r0, ch.u, ch.length, ch.w, offset, holes[:, 0], rho,
                                  s, mask, truepath.NEWTON_STEPS)


class RoundHole:
    """A round hole: the spot flips at r_eff from its axis."""

    def __init__(self, r_eff: float):
        self.r_eff = r_eff
        self.reach = r_eff  # how far from its centre a spot can read it

    def distance(self, p: np.ndarray, holes: np.ndarray) -> np.ndarray:
        """(B, H) the spot's distance at p (B, 2) (to compare with r = r_eff + level)."""
        d = p[:, None] - holes
        return np.sqrt(dot2(d, d))  # np.linalg.norm's very sum, without its reduction

    def terms(self, ch: Chord, holes: np.ndarray):
        return _round_terms(ch, holes)

    def enter_at(self, terms, j, r_in):
        return _round_enter_at(*(t[:, j] for t in terms), r_in)

    def leave_at(self, terms, j, r_out):
        return _round_leave_at(*(t[:, j] for t in terms), r_out)

    def enter_all(self, terms, r_in):
        return _round_enter_at(*terms, r_in)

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
