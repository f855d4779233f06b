"""How the cell reports what it measured: an estimate beside its hidden truth,
with the error in um (the API's and the recording's numbers), and the part of
the sniffer's path that a hole's close-up shows."""

from __future__ import annotations

from typing import Any

import numpy as np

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
