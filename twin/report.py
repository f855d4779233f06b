"""How the cell reports what it measured: an estimate beside its hidden truth,
with the error in um (the API's and the recording's numbers), and the part of
the sniffer's path that a hole's close-up shows.

The reports of the calibration, the sniffer, the peg, a hole and an insertion
are built here from a batch of one (its truth, model and state: `twin.cell`
publishes them); every number in them is the strategy's estimate, or the truth
the oracle gives beside it."""

from __future__ import annotations

from typing import Any

import numpy as np

from . import oracle
from .model import BEAMS, GRIPPER, MODULES, CellModel
from .scenario import Scenario
from .state import CellState, part_angle
from .truth import CellTruth
from .uncertainty import sigma_report, world_cov

DEG_PER_RAD = 180.0 / np.pi

#: a hole's report keeps the sniffer's path within this of its centre (mm), in at most this many vertices
CLOSEUP_MM = 8.0
CLOSEUP_POINTS = 400


def xy_mm(v) -> dict[str, float]:
    v = np.ravel(v)
    return {"x_mm": round(float(v[0]), 6), "y_mm": round(float(v[1]), 6)}


def xyz_mm(v) -> dict[str, float]:
    return {k: round(float(x), 6) for k, x in zip("xyz", np.ravel(v))}


def beside(estimate, truth) -> dict[str, Any]:
    """An xy estimate (mm) beside its truth, with the error in um."""
    e, t = np.ravel(estimate), np.ravel(truth)
    d = (e - t) * 1e3
    return {"estimate": xy_mm(e), "truth": xy_mm(t),
            "error_um": {"x": round(float(d[0]), 4), "y": round(float(d[1]), 4),
                         "radial": round(float(np.hypot(*d)), 4)}}


def scalar_beside(estimate, truth) -> dict[str, float]:
    e, t = float(np.ravel(estimate)[0]), float(np.ravel(truth)[0])
    return {"estimate_mm": round(e, 6), "truth_mm": round(t, 6), "error_um": round((e - t) * 1e3, 4)}


def angle_beside(estimate, truth) -> dict[str, float]:
    """An angle estimate (rad) beside its truth, in deg, with the error in mrad."""
    e, t = float(np.ravel(estimate)[0]), float(np.ravel(truth)[0])
    return {"estimate_deg": round(float(np.degrees(e)), 6), "truth_deg": round(float(np.degrees(t)), 6),
            "error_mrad": round((e - t) * 1e3, 4)}


def closeup_path(path: list, centre) -> list[list[float]]:
    """The vertices of a sniff's path (reported xy, mm) within CLOSEUP_MM of the hole's
    estimated centre, thinned evenly to at most CLOSEUP_POINTS."""
    c = np.ravel(centre)
    near = [p for p in path if np.hypot(p[0] - c[0], p[1] - c[1]) <= CLOSEUP_MM]
    step = max(1, int(np.ceil(len(near) / CLOSEUP_POINTS)))
    return [[round(float(x), 6), round(float(y), 6)] for x, y in near[::step]]


# ---- the cell's estimates beside the truth (a batch of one) -------------------------------------
def calibration(truth: CellTruth, model: CellModel, state: CellState) -> dict | None:
    """The beam calibration: each beam's angle beside its true and nominal ones,
    the angle's and the offset's errors, the fit's residual; None before one."""
    cal = state.estimates.get("calibration")
    if cal is None:
        return None
    mod, off = state.hidden["calibration"]
    err = oracle.calibration_errors(truth, cal, mod, off)
    beams = {}
    for j, name in enumerate(BEAMS):
        beams[name] = {
            "angle_deg": round(float(cal.angle[0, j] * DEG_PER_RAD), 6),
            "true_angle_deg": round(float(truth.beam_angle[0, j] * DEG_PER_RAD), 6),
            "nominal_angle_deg": round(float(model.beam_angle_nom_rad[j] * DEG_PER_RAD), 6),
            "angle_error_mrad": round(float(err["angle_rad"][0, j] * 1e3), 5),
            "offset_error_um": round(float(err["offset_mm"][0, j] * 1e3), 4),
            "residual_rms_um": round(float(cal.residual_rms[0, j] * 1e3), 4),
        }
    return {"module": MODULES[mod], "beams": beams, "c_origin_mm": xy_mm(cal.crossing[0])}


def sigma(state: CellState, what: str, est: dict) -> dict:
    """An estimate's standard deviation and 1-sigma ellipse from its own fit (where it has one)."""
    cov = world_cov(state.estimates, what, est)
    return sigma_report(None if cov is None else cov[0])


def _c_world(truth: CellTruth, state: CellState):
    return oracle.c_origin_world(truth, state.estimates["calibration"], *state.hidden["calibration"])


def sniffer(truth: CellTruth, model: CellModel, state: CellState, est: dict) -> dict:
    """The sniffer tip's position in the cross-beam frame, and its diameter."""
    sm = model.sniffer_module
    true = oracle.at_c(truth, sm, _c_world(truth, state), truth.sniffer_offset)
    return {"what": "sniffer", "module": MODULES[sm], **beside([est["x"][0], est["y"][0]], true),
            "diameter": scalar_beside(est["diameter"], 2 * model.sniffer_radius_mm), **sigma(state, "sniffer", est)}


def peg(truth: CellTruth, model: CellModel, state: CellState, est: dict) -> dict:
    """The held peg's position in the cross-beam frame; its diameter, or a prism's angle."""
    true = oracle.at_c(truth, GRIPPER, _c_world(truth, state), state.grasp)
    rep = {"what": "peg", "module": "gripper", **beside([est["x"][0], est["y"][0]], true), **sigma(state, "peg", est)}
    if "phi" in est:  # a prism: its angle in the gripper's frame (the platen grid's), beside the truth
        rep["angle"] = angle_beside(est["phi"], part_angle(truth, state) - truth.phi)
        rep["angle_ambiguous"] = bool(est["ambiguous"][0])
    else:
        rep["diameter"] = scalar_beside(est["diameter"], 2 * model.peg_radius_mm)
    return rep


def hole(truth: CellTruth, model: CellModel, state: CellState, h: int, est: dict,
         path: list | None = None) -> dict:
    """Hole h's centre in the sniffer's frame, the edge points heard, its diameter
    or a polygon's angle, and the close-up of the sniffer's path (if given)."""
    sm = model.sniffer_module
    true = oracle.hole_at(truth, sm, np.array([h]), truth.sniffer_offset)
    rep = {"what": "hole", "hole": h, "module": MODULES[sm], **beside(est["centre"], true),
           "edges_mm": [xy_mm(p) for p in est["edges"][0]], **sigma(state, "hole", est)}
    if "phi" in est:  # a polygonal hole: its angle in the sniffer's frame, beside the plate's
        rep["angle"] = angle_beside(est["phi"], truth.plate_rot - truth.phi)
    else:
        rep["diameter"] = scalar_beside(est["diameter"], 2 * model.hole_r_eff_mm)
    if path:
        rep["path_mm"] = closeup_path(path, est["centre"])
    return rep


def insertion(truth: CellTruth, model: CellModel, scenario: Scenario, state: CellState, h: int, res: dict,
              n: int) -> dict:
    """Insertion number n into hole h (`res`: twin.cycle.insertion_cycle's, a batch of
    one): its outcome, the target beside the ideal one, and the cycle's split."""
    out = res["outcome"]
    ideal = oracle.hole_at(truth, GRIPPER, np.array([h]), state.grasp)
    rep: dict[str, Any] = {
        "n": n,  # this cell's insertion number (the console's row)
        "hole": h,
        "strategy": scenario.strategy.kind,
        "outcome": {"inserted": bool(out["inserted"][0]),
                    "attempted": bool(out["attempted"][0]),
                    "declined": res["reason"][0] or None,
                    "radial_error_um": round(float(out["radial_error"][0] * 1e3), 4),
                    # the peg's axis minus the hole's, truly (what the paper's Fig. 8 plots); none
                    # when the strategy declined (the gripper never went to the hole)
                    "miss_um": [round(float(v * 1e3), 4) for v in out["miss"][0]] if out["attempted"][0]
                    else None,
                    "margin_um": round(model.insert_margin_mm * 1e3, 4),
                    "clearance_um": scenario.hole.clearance_um,
                    **({"angle_error_mrad": round(float(out["angle_error"][0] * 1e3), 4),
                        "overlap_um": round(float(out["overlap"][0] * 1e3), 4)} if "angle_error" in out else {})},
        "target": {**beside(res["target"][0], ideal), **sigma(state, "insertion", res.get("plan", {}))},
        "cycle_s": {k: round(float(v[0]), 4) for k, v in res["cycle_s"].items()},
    }
    if "plan" in res:  # the strategy's own prediction, before the insertion
        rep["target"]["p_miss"] = round(float(res["plan"]["p_miss"][0]), 6)
    return rep
