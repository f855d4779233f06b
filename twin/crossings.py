"""Beyond the paper: a module localized against the calibrated beams by
perpendicular crossings at sub-pitch offsets instead of one pass, so that its
own tooth error is estimated with its offset (`twin.lsq.offset_and_tooth`),
and the checks that tell a stale calibration from noise. Batch operations on
an Executor, like the rest of the strategy."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np

from .calibration import calibrate, cross_beam, crossing_spans, sub_pitch, switch_sigma
from .executor import Executor
from .lsq import flagged, offset_and_tooth
from .model import GRIPPER
from .state import TOOL_SNIFFER, tool_module
from .strategy import Op, _calibration, home, localize_sniffer_by_passes, pass_beams, rise, run
from .tooth import Tooth


def localize_by_crossings(ex: Executor, tool: int) -> Op:
    """A coarse +y pass (Algorithm 1) for a first C, then K crossings of each
    calibrated line, alternating direction when the strategy does, centred on
    that C; a least-squares fit of the module's offset and tooth error, with its
    covariance and residual. Returns the estimate in the module's reported (x, y)
    and corrected (q) coordinates."""
    sc, sg = ex.sc, ex.sc.strategy
    cal = _calibration(ex)
    module = tool_module(ex.model, tool)
    vp = sc.motion.pass_speed_mm_s
    coarse = yield from pass_beams(ex, tool, "setup", strict=False)
    c0 = np.stack([coarse["x"], coarse["y"]], axis=-1)
    s0 = cal.crossing - c0  # the tool is at (its module's position + s0) in the lines' frame, roughly
    spans = crossing_spans(ex)
    both = sg.opt("both_directions")
    beams, r_b, r_m, valid, signs = [], [], [], [], []
    for j in range(3):
        n = np.stack([-np.sin(cal.angle[:, j]), np.cos(cal.angle[:, j])], axis=-1)  # (B, 2)
        d = np.sum(n * cal.point[:, j], axis=-1)
        for i, f in enumerate(np.linspace(-0.5, 0.5, sg.sniffer_crossings_per_beam)):
            x = c0[:, 0] + f * spans[j] + sub_pitch(i + j, sc.modules.tooth_pitch_mm)
            y = (d - n[:, 0] * (x + s0[:, 0])) / n[:, 1] - s0[:, 1]
            sgn = -1.0 if (both and i % 2) else 1.0
            b, m, ok = yield from cross_beam(ex, module, tool, j, np.stack([x, y], axis=-1), sgn * n, vp)
            beams.append(j)
            signs.append(sgn)
            r_b.append(b)
            r_m.append(m)
            valid.append(ok)
    r_b, r_m, valid = np.stack(r_b, axis=1), np.stack(r_m, axis=1), np.stack(valid, axis=1)
    beam = np.array(beams)
    sigma = switch_sigma(ex, vp)
    c_q, cov, tooth, fit = offset_and_tooth(r_b, r_m, beam, valid, sigma, cal, sc.modules.tooth_pitch_mm,
                                            sgn=np.array(signs))
    c_r = tooth.invert(c_q)
    lost = ~valid.all(axis=1)  # a lost switch: that crossing is left out of the fit
    # every beam must keep at least two crossings for the fit to stand
    enough = np.all([valid[:, beam == j].sum(axis=1) >= 2 for j in range(3)], axis=0)
    return {"x": c_r[:, 0], "y": c_r[:, 1], "q": c_q, "cov": cov, "tooth": tooth, "diameter": coarse["diameter"],
            "ok": coarse["seen"] & enough, "seen": coarse["seen"], "chi2": fit["chi2"], "dof": fit["dof"],
            "consistent": ~flagged(fit["chi2"], fit["dof"], sg.false_alarm_p), "lost": lost}


def localize_sniffer(ex: Executor) -> Op:
    """The sniffer's localization against the cross-beam: by crossings when the
    strategy corrects tooth error (its own sniffer module), else by passes."""
    if not (ex.sc.strategy.opt("tooth_correction") and not ex.model.fig3):
        return (yield from localize_sniffer_by_passes(ex))
    est = yield from localize_by_crossings(ex, TOOL_SNIFFER)
    yield from rise(ex, ex.model.sniffer_module, "setup")
    ex.st.estimates["sniffer"] = est
    return est


def merge(old, new, mask: np.ndarray):
    """Per trial: `new` where mask, else `old` (dicts of batch arrays, a Tooth, a BeamCalibration)."""
    if isinstance(old, dict):
        return {k: merge(old[k], new[k], mask) if k in new else old[k] for k in old}
    if isinstance(old, np.ndarray) and old.ndim >= 1 and old.shape[0] == mask.shape[0]:
        return np.where(mask.reshape((-1,) + (1,) * (old.ndim - 1)), new, old)
    if isinstance(old, Tooth) or hasattr(old, "__dataclass_fields__"):
        changes = {f.name: merge(getattr(old, f.name), getattr(new, f.name), mask) for f in fields(old)
                   if isinstance(getattr(old, f.name), (np.ndarray, Tooth))}
        return replace(old, **changes)
    return old


def checked_setup(ex: Executor, localize) -> None:
    """The sniffer's localization, checked (fault checks on): where its crossings
    disagree with the calibrated lines beyond the sensors' noise, the beams have
    moved since they were calibrated; recalibrate them and localize again, in
    those trials only. `localize` runs the localization to its end."""
    est = ex.st.estimates["sniffer"]
    stale = ex.live & ~est["consistent"]
    ex.flag("calibration_stale", stale, "the sniffer's crossings disagree with the calibration "
            f"(chi-square {float(est['chi2'][0]):.1f} on {int(est['dof'][0])} dof)", "recalibrate",
            float(est["chi2"][0]))
    if not stale.any():
        return
    old_cal = ex.st.estimates["calibration"]
    sm = ex.model.sniffer_module
    with ex.only(sm, stale):  # out of the gripper's way
        run(home(ex, sm, "setup"))
    with ex.only(GRIPPER, stale):
        new_cal = run(calibrate(ex))
    ex.st.estimates["calibration"] = merge(old_cal, new_cal, stale & ex.live)
    with ex.only(sm, stale):
        localize()
    ex.st.estimates["sniffer"] = merge(est, ex.st.estimates["sniffer"], stale & ex.live)
