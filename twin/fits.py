"""From readings to estimates with their covariance (beyond the paper's
equations where the strategy asks for it): which tooth correction a module has,
passes averaged, a hole's centre from its edge points, and the noise and tooth
variance each carries. Batch functions of an Executor's stated figures; nothing
here reads the truth."""

from __future__ import annotations

import numpy as np

from .executor import Executor
from .localize import hole_from_edges
from .lsq import circle, flagged


def module_tooth(ex: Executor, module: int):
    """The strategy's estimate of a module's tooth error, or None (not estimated)."""
    if not ex.sc.strategy.opt("tooth_correction"):
        return None
    est = ex.st.estimates
    cal = est.get("calibration")
    if cal is not None and cal.module == module and cal.tooth is not None:
        return cal.tooth
    sn = est.get("sniffer")
    if sn is not None and module == ex.model.sniffer_module and "tooth" in sn:
        return sn["tooth"]
    return None


def combine(passes: list[dict], weights: list | None = None) -> dict:
    """Several passes of one object averaged: x, y, q, diameter, the covariance of
    the mean. `weights` (a scalar or (B,) each, default equal) per trial; a pass of
    weight 0 is left out. ok: some weight, and every pass used is ok."""
    b = passes[0]["x"].shape[0]
    w = [np.broadcast_to(np.asarray(1.0 if weights is None else weights[i], dtype=float), (b,))
         for i in range(len(passes))]
    total = sum(w)
    w = [wi / np.where(total > 0, total, 1.0) for wi in w]
    out = dict(passes[0])
    for key in ("x", "y", "diameter"):
        out[key] = sum(wi * p[key] for wi, p in zip(w, passes))
    if "q" in passes[0]:
        out["q"] = sum(wi[:, None] * p["q"] for wi, p in zip(w, passes))
        out["cov_noise"] = sum((wi**2)[:, None, None] * p["cov_noise"] for wi, p in zip(w, passes))
        out["cov"] = out["cov_noise"] + (passes[0]["cov"] - passes[0]["cov_noise"])  # (the tooth: alike in each)
        out["chi2"] = sum(np.where(wi > 0, p["chi2"], 0.0) for wi, p in zip(w, passes))
        out["consistent"] = np.logical_and.reduce([p["consistent"] | (wi == 0) for wi, p in zip(w, passes)])
    out["ok"] = (total > 0) & np.logical_and.reduce([p["ok"] | (wi == 0) for wi, p in zip(w, passes)])
    out["seen"] = np.logical_or.reduce([p["seen"] for p in passes])
    return out


def latency_shift(ex: Executor, speed: float) -> float:
    """How far past the switch a reading is latched on average, mm, when the
    strategy compensates latency (beyond the paper); 0 when it does not."""
    if not ex.sc.strategy.latency_compensation:
        return 0.0
    return speed * 0.5 * (ex.lat[0] + ex.lat[1])


def pass_reading_var(ex: Executor, speed: float) -> np.ndarray:
    """(3,) one pass reading's noise variance along each beam's normal, mm^2: the beams'
    level noise and jitter, and the latency spread at pass speed along the y pass."""
    lat_sd = (ex.lat[1] - ex.lat[0]) / np.sqrt(12.0) * speed * np.abs(np.cos(ex.model.beam_angle_nom_rad))
    return ex.sig_beam**2 + lat_sd**2


def sniff_sigma(ex: Executor) -> float:
    """An edge point's noise along the radius, mm (the sniffer's stated level noise and
    jitter, and its latency spread at sniffing speed)."""
    lat_sd = (ex.lat[1] - ex.lat[0]) / np.sqrt(12.0) * ex.sc.motion.sniff_speed_mm_s
    return max(float(np.hypot(ex.sig_sniff, lat_sd)), 1e-6)  # (a noiseless model: 1 nm)


def hole_estimate(ex: Executor, pts: np.ndarray, pattern: str) -> dict:
    """Centre (reported and corrected, `q`), diameter and covariance of a hole from
    its edge points (B, N, 2): Fig. 6's equations, the second diameter's x, or the
    least-squares circle. The covariance of the Fig. 6 equations is their
    midpoints' (two points per axis); the tooth error, estimated or not, is added."""
    tooth = module_tooth(ex, ex.model.sniffer_module)
    q = pts if tooth is None else tooth.apply(pts)
    sig = sniff_sigma(ex)
    if pattern == "circle":
        est = circle(q, np.ones(q.shape[:2], dtype=bool), sig)
        est["chord"] = np.abs(q[:, 1, 0] - q[:, 0, 0])
        # each point is off the circle by its noise and by what the tooth correction leaves
        # there (about independent from point to point: they are pitches apart)
        left = 0.0 if tooth is None else np.mean(tooth.sd_mm() ** 2, axis=1)
        est["consistent"] = ~flagged(est["chi2"] * sig**2 / (sig**2 + left), est["dof"], ex.sc.strategy.false_alarm_p)
    else:
        est = hole_from_edges(q[:, 0], q[:, 1], q[:, 2], q[:, 3])
        if pattern == "two_diameters":
            est["centre"] = np.stack([0.5 * (q[:, 4, 0] + q[:, 5, 0]), est["centre"][:, 1]], axis=-1)
            est["diameter"] = 0.5 * (est["diameter"] + np.abs(q[:, 5, 0] - q[:, 4, 0]))
        est["cov"] = np.broadcast_to(np.eye(2) * 0.5 * sig**2, (q.shape[0], 2, 2)).copy()
    est["cov"] = est["cov"] + tooth_var(ex, tooth)
    est["q"] = est["centre"]
    if tooth is not None:
        est["centre"] = tooth.invert(est["q"])
    return est


def tooth_var(ex: Executor, tooth) -> np.ndarray:
    """(B, 2, 2) variance that a module's tooth error adds at one place: what is left
    of it after the correction, or, uncorrected, a sine of the stated amplitude at a
    phase nobody knows (a^2 / 2 per axis)."""
    if tooth is not None:
        return tooth.var()
    a = ex.sc.modules.tooth_amplitude_um * 1e-3
    return np.broadcast_to(np.eye(2) * 0.5 * a * a, (ex.st.batch, 2, 2)).copy()
