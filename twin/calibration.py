"""The beam calibration (twin-physics section 4; paper 3.2.2: "performed by
accurately measuring a few points along each beam with a calibration tool"):
the only off-line step. A module holds a cylinder of known diameter (the
gripper the calibration pin; the sniffer its tip), passes once along +y to find
the beams and the cross-beam, then crosses each beam perpendicularly at K
points spread over the aperture, centred on the cross-beam that pass found;
each break/make midpoint is a point on the beam line, and a line fit gives the
beam's angle and offset in that module's reported frame. A batch operation on
an Executor, like the rest of the strategy (`twin.strategy`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .errors import InterlockError, StrategyError
from .events import Calibration
from .executor import Executor
from .faults import knock_beam
from .gripper import note_calibration_tool, open_fingers, take_pin
from .localize import BeamCalibration, fit_line
from .lsq import lines_and_tooth
from .model import GRIPPER, MODULES
from .state import HELD_NONE, TOOL_HELD, TOOL_SNIFFER
from .strategy import Op, _full, grip, home, latency_shift, pass_z, pass_zone, rise


def calibrate(ex: Executor, module: int = GRIPPER, points: int | None = None) -> Op:
    """Cross each beam perpendicularly at K points along the aperture with a
    known cylinder (the gripper holds the calibration pin; the sniffer uses its
    tip); each break/make midpoint is a point on the beam line; fit a line.
    The off-line step is supervised: injected reading drops are off while it runs."""
    ex.inject = False
    try:
        return (yield from _calibrate(ex, module, points))
    finally:
        ex.inject = True


#: the calibration's crossings keep this far inside the aperture (the cross-beam's
#: own x is off the aperture's centre by its install error, about 1 mm at most), mm
APERTURE_MARGIN_MM = 1.5
#: each crossing runs this far either side of the beam line: the tool's radius, the
#: speed ramp (2.5 mm at the defaults) and the line's uncertainty at the crossing, mm
CROSSING_HALF_MM = 6.0


def crossing_spans(ex: Executor) -> tuple[float, float, float]:
    """Spread along x of each beam's crossings: `calibration.span_mm`, cut so that a
    perpendicular crossing of a beam at its angle stays inside the aperture."""
    cb, span = ex.sc.crossbeam, ex.sc.calibration.span_mm
    out = []
    for j, th in enumerate(ex.model.beam_angle_nom_rad):
        room = cb.aperture_half_width_mm - APERTURE_MARGIN_MM - CROSSING_HALF_MM * abs(np.sin(th))
        if room <= 0:
            raise StrategyError(f"calibration: a perpendicular crossing of beam {'MNP'[j]} at "
                                f"{np.degrees(th):.1f} deg does not fit the {2 * cb.aperture_half_width_mm} mm "
                                f"aperture")
        out.append(min(span, 2 * room))
    return (out[0], out[1], out[2])


#: successive crossings step their phase against the tooth pitch by the golden ratio: every
#: phase is visited evenly and none tracks the position along the beam (the line's own slope)
GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def sub_pitch(i: int, pitch: float) -> float:
    """The i-th crossing's sub-pitch offset along x, mm, within +- pitch / 2."""
    return ((i * GOLDEN) % 1.0 - 0.5) * pitch


def switch_sigma(ex: Executor, speed: float) -> float:
    """A perpendicular crossing's switch noise along the beam's normal, mm: its level
    noise and jitter, and the latency spread (the sensors' stated figures)."""
    lat_sd = (ex.lat[1] - ex.lat[0]) / np.sqrt(12.0) * speed
    return float(np.hypot(ex.sig_beam, lat_sd))


def cross_beam(ex: Executor, module: int, tool: int, beam: int, on: np.ndarray, u: np.ndarray, speed: float) -> Op:
    """Cross beam `beam` with `tool` along unit vector u (2,) through module position
    `on` (B, 2), at constant speed over CROSSING_HALF_MM either side. Returns the
    reported xy latched at break and make (B, 2) each, latency compensated when the
    strategy does, and (B,) whether both were seen."""
    ex.move(module, xy=on - CROSSING_HALF_MM * u, cat="setup")
    yield
    mv = ex.move(module, xy=on + CROSSING_HALF_MM * u, speed=speed, cat="setup")
    yield
    lat = mv.beams[tool]
    shift = latency_shift(ex, speed) * u
    r = lat.of(beam)[3]  # this beam's readings alone: another crossed in passing is not refined
    return r[:, 0] - shift, r[:, 1] - shift, lat.valid[:, beam].all(axis=-1)


def _calibrate(ex: Executor, module: int, points: int | None) -> Op:
    st, sc = ex.st, ex.sc
    cal = sc.calibration
    k = points or cal.points_per_beam
    if sc.strategy.opt("tooth_correction") and points is None:
        k = max(k, cal.tooth_points_per_beam)
    tool = TOOL_HELD if module == GRIPPER else TOOL_SNIFFER
    if module == GRIPPER and np.any(st.gripped[ex.live] != HELD_NONE):
        raise InterlockError("calibration: the gripper must be empty to take the calibration pin")
    if module != GRIPPER and ex.model.fig3:
        raise InterlockError("calibration: with the sniffer on the gripper, calibrate with the gripper")
    spans = crossing_spans(ex)
    yield from rise(ex, module, "setup")
    if module == GRIPPER:
        yield from grip(ex, True, "setup", "take calibration pin")
        take_pin(ex)
    z = pass_z(ex, tool)
    vp = sc.motion.pass_speed_mm_s
    # a coarse +y pass first: the unknown start offsets (+-5 mm) are larger than a
    # perpendicular crossing may safely travel inside the aperture
    x_c, y0, y1 = pass_zone(ex, tool)
    ex.move(module, xy=_full(ex, [x_c, y0]), cat="setup")
    yield
    ex.move(module, z=z, cat="setup")
    yield
    mv = ex.move(module, xy=_full(ex, [x_c, y1]), speed=vp, cat="setup")
    yield
    coarse = mv.beams[tool]
    ex.fail(~coarse.valid.all(axis=(1, 2)) & ex.moving(module), "calibration: coarse pass", StrategyError,
            "calibration: the coarse pass did not see all three beams")
    y_on = coarse.r_latch[..., 1].mean(axis=-1)  # (B, 3) reported y of each beam at x_c
    # re-centre on the cross-beam the coarse pass found (eq. 3 with the nominal angles):
    # the crossings then stay in the aperture whatever the module's start offset
    th_n, th_p = ex.model.beam_angle_nom_rad[1], ex.model.beam_angle_nom_rad[2]
    k_x = (y_on[:, 1] - y_on[:, 2]) / (np.tan(th_n) - np.tan(th_p))
    x_mid = np.where(ex.moving(module), x_c - k_x, x_c)
    tooth_on = sc.strategy.opt("tooth_correction")
    both = sc.strategy.opt("both_directions")
    readings = []  # (beam, break xy, make xy) of every crossing
    for j in range(3):
        th = ex.model.beam_angle_nom_rad[j]
        n = np.array([-np.sin(th), np.cos(th)])
        for i, f in enumerate(np.linspace(-0.5, 0.5, k)):
            x = x_mid + f * spans[j] + (sub_pitch(i, sc.modules.tooth_pitch_mm) if tooth_on else 0.0)
            on = np.stack([x, y_on[:, j] + np.tan(th) * (x - x_c)], axis=-1)
            sgn = -1.0 if (both and i % 2) else 1.0  # alternate: hysteresis and latency cancel in the fit
            r_b, r_m, ok = yield from cross_beam(ex, module, tool, j, on, sgn * n, vp)
            ex.fail(~ok & ex.moving(module), f"calibration: beam {'MNP'[j]} crossing", StrategyError,
                    f"calibration: beam {'MNP'[j]} gave no break/make at crossing {i + 1} of {k}")
            readings.append((j, r_b, r_m, sgn))
    yield from rise(ex, module, "setup")
    if tooth_on:
        beam = np.array([j for j, _, _, _ in readings])
        r_b = np.stack([b for _, b, _, _ in readings], axis=1)
        r_m = np.stack([m for _, _, m, _ in readings], axis=1)
        sigma = switch_sigma(ex, vp)
        result, tooth, _ = lines_and_tooth(r_b, r_m, beam, np.ones(r_b.shape[:2], bool), sigma,
                                           sc.modules.tooth_pitch_mm, module, spans,
                                           sgn=np.array([g for _, _, _, g in readings]))
        result = replace(result, tooth=tooth)
    else:
        pts = np.stack([0.5 * (b + m) for _, b, m, _ in readings], axis=1).reshape(st.batch, 3, k, 2)
        angle = np.zeros((st.batch, 3))
        point = np.zeros((st.batch, 3, 2))
        rms = np.zeros((st.batch, 3))
        for j in range(3):
            angle[:, j], point[:, j], rms[:, j] = fit_line(pts[:, j])
        result = BeamCalibration(angle, point, rms, module=module, span_mm=spans)
    st.estimates["calibration"] = result
    knock_beam(ex)  # an injected fault, if any: beam N knocked after it was measured
    note_calibration_tool(ex, module)
    if module == GRIPPER:
        yield from grip(ex, False, "setup", "put back calibration pin")
        open_fingers(ex, into_bin=False)
    yield from home(ex, module, "setup")
    ex.emit(Calibration(float(ex.now()[0]), MODULES[module], k))
    return result
