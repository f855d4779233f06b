"""Latching sensor hits: from switching points on a segment to the controller's
readings (reported position at switch time + latency), and cutting a set of
hits where a motion stops early. Shared by every move, pass, search and e-stop."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import motion
from .sensors import BeamHits, SniffHits


@dataclass(frozen=True)
class Latched:
    """Readings of one sensor group over one segment, K = 1 squeezed.
    Axis -1 of the event arrays is the switch kind (0: break/enter, 1: make/leave)."""

    s: np.ndarray  # (B, G, 2) path coordinate of the true switch, mm
    valid: np.ndarray  # (B, G, 2)
    t: np.ndarray  # (B, G, 2) true switch time, s from the segment's start
    t_latch: np.ndarray  # (B, G, 2) latch time
    r_latch: np.ndarray  # (B, G, 2, 2) reported xy latched by the controller, mm


def latch(seg: motion.Segment, s: np.ndarray, valid: np.ndarray, lat_range_s: tuple[float, float],
          rng: np.random.Generator) -> Latched:
    """s, valid: (B, G, 2). Latency is drawn per switch, uniform in lat_range_s."""
    b = s.shape[0]
    if not valid.any():  # nothing switched: no reading to latch
        z = np.zeros(s.shape)
        return Latched(s, valid, z, z, np.zeros(s.shape + (2,)))
    flat = s.reshape(b, -1)
    t = motion.t_at(seg, flat)
    lat = rng.uniform(lat_range_s[0], lat_range_s[1], flat.shape)
    tl = t + lat
    r = motion.point_at_t(seg, tl)[..., :2]
    return Latched(s, valid, t.reshape(s.shape), tl.reshape(s.shape), r.reshape(s.shape + (2,)))


def _pending(after: np.ndarray, v: np.ndarray, noise0: np.ndarray) -> np.ndarray:
    """Pending level noise once the switches in v (B, G, 2) have happened."""
    return np.where(v[..., 1], after[..., 1], np.where(v[..., 0], after[..., 0], noise0))


def beam_state_at(h: BeamHits, blocked0: np.ndarray, noise0: np.ndarray,
                  s_cut: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(valid restricted to s <= s_cut, blocking state, pending noise there), K = 1."""
    v = h.valid[:, 0] & (h.s[:, 0] <= s_cut[:, None, None])
    broke, made = v[..., 0], v[..., 1]
    return v, (blocked0 | broke) & ~made, _pending(h.after[:, 0], v, noise0)


def sniff_state_at(h: SniffHits, hole0: np.ndarray, noise0: np.ndarray,
                   s_cut: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(valid restricted to s <= s_cut, hole index, pending noise there), K = 1."""
    v = h.valid[:, 0] & (h.s[:, 0] <= s_cut[:, None, None])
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
