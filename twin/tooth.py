"""The strategy's own model of a module's microstepping (tooth) error (beyond
the paper). The error is periodic with the platen's known tooth pitch, per axis
and per module (twin-physics section 2), so it is linear in two coefficients
per axis:

    tau(r) = alpha sin(2 pi r / pitch) + beta cos(2 pi r / pitch)

The strategy estimates (alpha, beta) for x and y from crossings at sub-pitch
offsets and then works in corrected coordinates q = r + tau(r), in which the
module's reported position maps to the work surface through the smooth platen
map only. Nothing here reads the truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


def basis(r: np.ndarray, pitch: float) -> np.ndarray:
    """(..., 2) reported xy -> (..., 2, 4): d q / d coefficients, the columns
    (alpha_x, beta_x, alpha_y, beta_y)."""
    w = TWO_PI / pitch
    s, c = np.sin(w * r), np.cos(w * r)
    z = np.zeros_like(s[..., 0])
    return np.stack([np.stack([s[..., 0], c[..., 0], z, z], axis=-1),
                     np.stack([z, z, s[..., 1], c[..., 1]], axis=-1)], axis=-2)


@dataclass(frozen=True)
class Tooth:
    """One module's estimated tooth error: coef (B, 4) mm, its covariance (B, 4, 4) mm^2."""

    coef: np.ndarray
    cov: np.ndarray
    pitch: float

    @classmethod
    def none(cls, batch: int, pitch: float) -> Tooth:
        return cls(np.zeros((batch, 4)), np.zeros((batch, 4, 4)), pitch)

    def _expand(self, x: np.ndarray, extra: int) -> np.ndarray:
        return x.reshape(x.shape[:1] + (1,) * extra + x.shape[1:])

    def tau(self, r: np.ndarray) -> np.ndarray:
        """(B, ..., 2) reported xy -> the estimated tooth error there (B, ..., 2)."""
        c = self._expand(self.coef, r.ndim - 2)
        return np.einsum("...ij,...j->...i", basis(r, self.pitch), c)

    def apply(self, r: np.ndarray) -> np.ndarray:
        """Reported -> corrected coordinates q = r + tau(r)."""
        return r + self.tau(r)

    def invert(self, q: np.ndarray) -> np.ndarray:
        """Corrected -> reported: the r with r + tau(r) = q (fixed point; the slope
        of tau is below 2 pi * 2 um / 1 mm = 0.013, so each step gains two digits)."""
        r = q.copy()
        for _ in range(4):
            r = q - self.tau(r)
        return r

    def var(self) -> np.ndarray:
        """(B, 2, 2) the variance the correction leaves at one place of unknown phase."""
        return np.einsum("bi,ij->bij", self.sd_mm() ** 2, np.eye(2))

    def sd_mm(self) -> np.ndarray:
        """(B, 2) rms error of the correction per axis, over the phase."""
        v = np.diagonal(self.cov, axis1=1, axis2=2)
        return np.sqrt(0.5 * np.stack([v[:, 0] + v[:, 1], v[:, 2] + v[:, 3]], axis=-1))
