"""Latching sensor hits: from switching points on a segment to the controller's
readings (reported position at switch time + latency), and cutting a set of
hits where a motion stops early. Shared by every move, pass, search and e-stop."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache, cached_property

import numpy as np
from numba import njit

from . import motion
from .sensors import BeamHits, SniffHits


class Latched:
    """Readings of one sensor group over one segment, K = 1 squeezed.
    Axis -1 of the event arrays is the switch kind (0: break/enter, 1: make/leave).

    Which switches happened (`valid`) and every random draw (latencies included) are
    fixed when the motion runs; the switch points are taken to full precision (the
    sensors' Newton steps on the exact path) and timed when a reading is first read.
    A reading nobody reads (an approach move's, another beam's) costs nothing, and
    reading it later gives the very numbers it would have given at once. One
    group's readings (`of`: one beam's) are solved alone when asked for alone."""

    def __init__(self, valid: np.ndarray, solve: Callable[[int | None], tuple], t0: np.ndarray | None = None):
        self.valid = valid  # (B, G, 2)
        #: group g or None -> (s, t, t_latch, r_latch) of group g (or all) from the segment's start, memoized
        self._solve = solve
        self._t0 = t0  # (B,) the segment's start time, s (None: times from the segment's start)
        self._groups: dict[int, tuple] = {}

    @classmethod
    def fixed(cls, s, valid, t, t_latch, r_latch) -> Latched:
        every = (s, t, t_latch, r_latch)
        return cls(valid, lambda g=None: every if g is None else tuple(a[:, g] for a in every))

    def _timed(self, s, t, tl, r) -> tuple:
        if self._t0 is not None:
            shape = (-1,) + (1,) * (t.ndim - 1)
            t, tl = t + self._t0.reshape(shape), tl + self._t0.reshape(shape)
        return s, t, tl, r

    def of(self, g: int) -> tuple:
        """(s, t, t_latch, r_latch) of group g alone: (B, 2) each, r_latch (B, 2, 2)."""
        if "_at" in self.__dict__:
            return tuple(a[:, g] for a in self._at)
        if g not in self._groups:
            self._groups[g] = self._timed(*self._solve(g))
        return self._groups[g]

    def seen(self, valid: np.ndarray, t0: np.ndarray) -> Latched:
        """The same readings restricted to `valid`, timed from `t0` (B,) on the module's clock."""
        return Latched(valid, self._solve, t0)

    @cached_property
    def _at(self) -> tuple:
        return self._timed(*self._solve(None))

    @property
    def s(self) -> np.ndarray:
        """(B, G, 2) path coordinate of the true switch, mm."""
        return self._at[0]

    @property
    def t(self) -> np.ndarray:
        """(B, G, 2) true switch time, s."""
        return self._at[1]

    @property
    def t_latch(self) -> np.ndarray:
        """(B, G, 2) latch time, s."""
        return self._at[2]

    @property
    def r_latch(self) -> np.ndarray:
        """(B, G, 2, 2) reported xy latched by the controller, mm."""
        return self._at[3]


def latch(seg: motion.Segment, s: Callable[[int | None], np.ndarray], valid: np.ndarray,
          lat_range_s: tuple[float, float], rng: np.random.Generator) -> Latched:
    """s(g) the switch points of group g, (B, 2), or of all (g None: (B, G, 2)),
    solved on first use; valid (B, G, 2). Latency is drawn per switch, uniform in
    lat_range_s, now."""
    b = valid.shape[0]
    if not valid.any():  # nothing switched: no reading to latch
        z = np.zeros(valid.shape)
        return Latched.fixed(z, valid, z, z, np.zeros(valid.shape + (2,)))
    lat = rng.uniform(lat_range_s[0], lat_range_s[1], (b, valid[0].size))

    @cache
    def solve(g=None):
        sv = s(g)
        lg = lat if g is None else lat.reshape(valid.shape)[:, g]
        return timing(seg, sv, lg)
    return Latched(valid, solve)


def timing(seg: motion.Segment, sv: np.ndarray, lat: np.ndarray) -> tuple:
    """(s, t, t_latch, r_latch) of switches at sv (B, ...) with latencies lat (B, ...):
    elementwise, so any subset of the switches gets the same numbers."""
    b = sv.shape[0]
    t = motion.t_at(seg, sv.reshape(b, -1))
    tl = t + lat.reshape(b, -1)
    r = motion.point_at_t(seg, tl)[..., :2]
    return sv, t.reshape(sv.shape), tl.reshape(sv.shape), r.reshape(sv.shape + (2,))


def _pending(after: np.ndarray, v: np.ndarray, noise0: np.ndarray) -> np.ndarray:
    """Pending level noise once the switches in v (B, G, 2) have happened."""
    return np.where(v[..., 1], after[..., 1], np.where(v[..., 0], after[..., 0], noise0))


@njit(cache=True)
def _beams_after(v, blocked, noise, after):
    """The blocking state and pending level noise (B, G), in place, once the switches
    in v (B, G, 2) have happened: `_pending`, and broken if it was or broke, unless
    it made."""
    b, g = blocked.shape
    for i in range(b):
        for j in range(g):
            broke, made = v[i, j, 0], v[i, j, 1]
            blocked[i, j] = (blocked[i, j] or broke) and not made
            noise[i, j] = after[i, j, 1] if made else (after[i, j, 0] if broke else noise[i, j])


def beam_state_at(h: BeamHits, blocked: np.ndarray, noise: np.ndarray, s_cut: np.ndarray | None) -> np.ndarray:
    """Valid restricted to s <= s_cut (B, 3, 2), K = 1; s_cut None: the whole segment
    (its switch points are not needed). The tool's blocking state and pending noise
    (B, 3) each, a view of the cell's state, are brought to where it stops, in place."""
    v = h.valid[:, 0] if s_cut is None else h.valid[:, 0] & (h.s[:, 0] <= s_cut[:, None, None])
    _beams_after(v, blocked, noise, h.after[:, 0])
    return v


def sniff_state_at(h: SniffHits, hole0: np.ndarray, noise0: np.ndarray,
                   s_cut: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(valid restricted to s <= s_cut, hole index, pending noise there), K = 1;
    s_cut None: the whole segment."""
    v = h.valid[:, 0] if s_cut is None else h.valid[:, 0] & (h.s[:, 0] <= s_cut[:, None, None])
    nh = v.shape[1]
    inside0 = hole0[:, None] == np.arange(nh)[None]
    now_in = (inside0 | v[..., 0]) & ~v[..., 1]
    hole = np.where(now_in.any(axis=1), np.argmax(now_in, axis=1), -1)
    return v, hole, _pending(h.after[:, 0], v, noise0)


def first(lat: Latched, kind: int, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Earliest latched event of `kind` over the group axis: (found (B,), index (B,))."""
    v = lat.valid[..., kind] if mask is None else lat.valid[..., kind] & mask
    t = np.where(v, lat.t_latch[..., kind], np.inf)
    idx = np.argmin(t, axis=1)
    return v.any(axis=1), idx
