"""The true path of a module's axis near points on reported straight lines, for
the sensors' Newton refinements (twin-physics section 3).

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
"""

from __future__ import annotations

import numpy as np

from .truth import TWO_PI, CellTruth

#: the field's linearization error allowed before a point is evaluated afresh, mm
FIELD_TOL_MM = 1e-9


def _sum_terms(x: np.ndarray) -> np.ndarray:
    """Sum over the last (few-term) axis, as a chain of adds (a reduction over an
    axis of length 3 is slower than the adds)."""
    out = x[..., 0].copy()
    for t in range(1, x.shape[-1]):
        out += x[..., t]
    return out


class TruePath:
    """The true axis positions of N points, each on its own reported line
    r0 + u s (N, 2) of trial `rows` (N,), near path coordinate `s0` (N,), mm."""

    def __init__(self, truth: CellTruth, module: int, rows: np.ndarray, r0: np.ndarray, u: np.ndarray,
                 s0: np.ndarray):
        self.r0, self.u = r0, u
        self.ms1 = 1.0 + truth.mod_scale[rows, module]  # (N, 2)
        self.b = truth.b[rows, module]
        g = 1.0 + truth.scale[rows]
        self.gc, self.gs = g * np.cos(truth.phi[rows]), g * np.sin(truth.phi[rows])
        self.tp = truth.tooth_phase[rows, module]  # (N, 2)
        self.ta, self.tw = truth.tooth_amp, TWO_PI / truth.tooth_pitch
        self.amp, self.k, self.ph = truth.field_amp[rows], truth.field_k[rows], truth.field_phase[rows]
        dq = self.ms1 * u  # dq/ds
        self.rate = self.k[..., 0] * dq[:, None, None, 0] + self.k[..., 1] * dq[:, None, None, 1]  # (N, 2, T)
        # how far a point may travel from its anchor: |F''| <= sum A |k|^2 (along a unit line)
        self.reach = np.sqrt(2.0 * FIELD_TOL_MM / max(truth.field_curvature, 1e-300))
        self.s0 = np.array(s0, dtype=float)
        self.f0 = np.zeros(r0.shape)
        self.f1 = np.zeros(r0.shape)
        self._anchor(slice(None))
        self.dp_lin = self._linear(dq)

    def _r(self, s: np.ndarray) -> np.ndarray:
        return self.r0 + self.u * s[:, None]

    def _linear(self, q: np.ndarray) -> np.ndarray:
        return np.stack([self.gc * q[:, 0] - self.gs * q[:, 1], self.gs * q[:, 0] + self.gc * q[:, 1]], axis=-1)

    def _anchor(self, idx) -> None:
        """The field's value and slope along the line at s0, for the points `idx`."""
        q = self.ms1[idx] * self._r(self.s0)[idx] + self.b[idx]
        k = self.k[idx]
        arg = k[..., 0] * q[:, None, None, 0] + k[..., 1] * q[:, None, None, 1] + self.ph[idx]
        amp = self.amp[idx]
        self.f0[idx] = _sum_terms(amp * np.sin(arg))
        self.f1[idx] = _sum_terms(amp * np.cos(arg) * self.rate[idx])

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) true axis position at s (N,), mm, and its derivative along s."""
        far = np.abs(s - self.s0) > self.reach
        if far.any():  # travelled beyond the linear field's reach: anchor there
            self.s0 = np.where(far, s, self.s0)
            self._anchor(far)
        r = self._r(s)
        arg = self.tw * r + self.tp
        p = self._linear(self.ms1 * r + self.b) + self.f0 + self.f1 * (s - self.s0)[:, None]
        return p + self.ta * np.sin(arg), self.dp_lin + self.f1 + self.ta * self.tw * np.cos(arg) * self.u
