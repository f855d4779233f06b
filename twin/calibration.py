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

import numpy as np

from .errors import InterlockError, StrategyError
from .events import Calibration
from .executor import Executor
from .faults import knock_beam
from .gripper import note_calibration_tool, open_fingers, take_pin
from .localize import BeamCalibration, fit_line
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


def _calibrate(ex: Executor, module: int, points: int | None) -> Op:
    st, sc = ex.st, ex.sc
    cal = sc.calibration
    k = points or cal.points_per_beam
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
    ex.fail(~coarse.valid.all(axis=(1, 2)), "calibration: coarse pass", StrategyError,
            "calibration: the coarse pass did not see all three beams")
    y_on = coarse.r_latch[..., 1].mean(axis=-1)  # (B, 3) reported y of each beam at x_c
    # re-centre on the cross-beam the coarse pass found (eq. 3 with the nominal angles):
    # the crossings then stay in the aperture whatever the module's start offset
    th_n, th_p = ex.model.beam_angle_nom_rad[1], ex.model.beam_angle_nom_rad[2]
    k_x = (y_on[:, 1] - y_on[:, 2]) / (np.tan(th_n) - np.tan(th_p))
    x_mid = np.where(ex.live, x_c - k_x, x_c)
    pts = np.zeros((st.batch, 3, k, 2))
    for j in range(3):
        th = ex.model.beam_angle_nom_rad[j]
        n = np.array([-np.sin(th), np.cos(th)])
        for i, f in enumerate(np.linspace(-0.5, 0.5, k)):
            x = x_mid + f * spans[j]
            on = np.stack([x, y_on[:, j] + np.tan(th) * (x - x_c)], axis=-1)
            ex.move(module, xy=on - CROSSING_HALF_MM * n, cat="setup")
            yield
            mv = ex.move(module, xy=on + CROSSING_HALF_MM * n, speed=vp, cat="setup")
            yield
            lat = mv.beams[tool]
            ok = lat.valid[:, j].all(axis=-1)
            ex.fail(~ok, f"calibration: beam {'MNP'[j]} crossing", StrategyError,
                    f"calibration: beam {'MNP'[j]} gave no break/make at crossing {i + 1} of {k}")
            pts[:, j, i] = lat.r_latch[:, j].mean(axis=1) - latency_shift(ex, vp) * n
    yield from rise(ex, module, "setup")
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
