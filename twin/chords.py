"""Straight segments of a module's reported path and the true tool path along
them (twin-physics section 3): the chord between the true end points, on which
every switching condition has a closed form, and the Newton steps on the exact
path that take a switch from there to well below 0.001 um."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import truepath
from .truepath import path_args, refine_lines


@dataclass(frozen=True)
class Chord:
    """A batch of straight xy segments and their true tool paths."""

    r0: np.ndarray  # (B, K, 2) reported start
    u: np.ndarray  # (B, K, 2) reported unit direction
    length: np.ndarray  # (B, K) reported length
    p0: np.ndarray  # (B, K, 2) true tool position at s = 0
    w: np.ndarray  # (B, K, 2) true tool displacement per reported mm along the chord


def dot2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The dot product over a last axis of length 2: a0 b0 + a1 b1, the very sum
    np.sum(a * b, axis=-1) makes, without the reduction's overhead on small rows."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def chord(p0: np.ndarray, p1: np.ndarray, offset: np.ndarray, r0: np.ndarray, r1: np.ndarray) -> Chord:
    """Chords for segments r0 -> r1 (B, K, 2) reported xy whose module axis is
    truly at p0 -> p1 (B, K, 2); the tool sits at `offset` (B, 2) from the axis."""
    d = r1 - r0
    length = np.linalg.norm(d, axis=-1)
    safe = np.where(length > 0, length, 1.0)[..., None]
    off = offset[:, None, :]
    return Chord(r0, d / safe, length, p0 + off, (p1 - p0) / safe)


def refine_line(truth, module: int, offset: np.ndarray, ch: Chord, ib: np.ndarray, ik: np.ndarray,
                nn: np.ndarray, qq: np.ndarray, target: np.ndarray, slope: np.ndarray, sv: np.ndarray) -> np.ndarray:
    """Newton on the exact path for N switches against lines: the tool's signed
    distance nn . (p_true(s) - qq) (N,) equals `target`, on chord (ib, ik) (N,) each,
    from the chord's solution sv (N,), with the path's own derivative (twin.truepath's kernel);
    `slope` (the chord's) is the step where the path's vanishes (grazing)."""
    return refine_lines(*path_args(truth, module), ib, ch.r0[ib, ik], ch.u[ib, ik], ch.length[ib, ik], offset[ib],
                        nn, qq, target, slope, sv, truepath.NEWTON_STEPS)
