"""A jog's plan, before anything moves: where it ends, its legs (up first, across,
then down), each leg's speed within the motion limits, and its planned duration
against the cell's limit. `twin.cell.Cell.jog` checks the legs against the
interlocks and runs them."""

from __future__ import annotations

import numpy as np

from . import motion
from .scenario import MIN_SPEED_MM_S, MotionCfg

#: the slowest jog (mm/s): below it a jog is a way to hold the cell, not to move it (a scenario's
#: speeds have the same floor)
MIN_JOG_SPEED_MM_S = MIN_SPEED_MM_S

Leg = tuple[str, object]  # ("xy", (1, 2) target) or ("z", target z)


def goal(here: np.ndarray, delta_mm, target_mm) -> np.ndarray:
    """Where a jog ends: `here` + `delta_mm`, or `target_mm` with None keeping an axis."""
    if (delta_mm is None) == (target_mm is None):
        raise ValueError("give exactly one of delta_mm or target_mm")
    if delta_mm is not None:
        return here + np.asarray(delta_mm, dtype=float)
    return np.array([here[i] if v is None else float(v) for i, v in enumerate(target_mm)])


def theta_goal(here_rad: float, dtheta_deg: float | None, theta_deg: float | None) -> float:
    """Where a theta jog ends (reported, rad): `here_rad` + `dtheta_deg`, or `theta_deg`."""
    if (dtheta_deg is None) == (theta_deg is None):
        raise ValueError("a theta jog is dtheta_deg or theta_deg alone (no xy or z move with it)")
    target = np.radians(theta_deg) if theta_deg is not None else here_rad + np.radians(dtheta_deg)
    if not np.isfinite(target) or abs(target) > 2 * np.pi:
        raise ValueError("theta must stay within +-360 deg")
    return float(target)


def legs(here: np.ndarray, end: np.ndarray) -> list[Leg]:
    """Up first, across, then down: a move in both xy and z never sweeps low."""
    out: list[Leg] = []
    z_change = abs(end[2] - here[2]) > 1e-12
    if z_change and end[2] > here[2]:
        out.append(("z", float(end[2])))
        z_change = False
    if np.any(np.abs(end[:2] - here[:2]) > 1e-12):
        out.append(("xy", end[None, :2]))
    if z_change:
        out.append(("z", float(end[2])))
    return out


def leg_speed(mo: MotionCfg, v: float | None, axis: str) -> float | None:
    """A leg's commanded speed (None: the axis's own), refused above the axis's limit."""
    if v is None:
        return None
    cap = mo.xy_speed_mm_s if axis == "xy" else mo.z_speed_mm_s
    if v > cap:
        raise ValueError(f"speed_mm_s {v} exceeds the {axis} limit {cap} mm/s")
    return v


def check_duration(mo: MotionCfg, here: np.ndarray, steps: list[Leg], speeds, max_motion_s: float | None) -> None:
    """Refuse a jog planned to take longer than `max_motion_s` (it would hold the cell)."""
    if max_motion_s is None:
        return
    r0, total = here[None].copy(), 0.0
    for (kind, target), v in zip(steps, speeds):
        r1 = r0.copy()
        if kind == "xy":
            r1[:, :2] = target
            seg = motion.plan(r0, r1, v or mo.xy_speed_mm_s, mo.xy_accel_mm_s2)
        else:
            r1[:, 2] = target
            seg = motion.plan(r0, r1, v or mo.z_speed_mm_s, mo.z_accel_mm_s2)
        total += float(seg.duration[0])
        r0 = r1
    if total > max_motion_s:
        raise ValueError(f"the jog would take {total:.4g} s, beyond the limit of {max_motion_s:g} s: "
                         "give a higher speed_mm_s or a shorter move")


def plan(mo: MotionCfg, here: np.ndarray, delta_mm, target_mm, speed_mm_s: float | None,
         max_motion_s: float | None) -> tuple[np.ndarray, list[Leg], list[float | None]]:
    """(the goal, its legs, their speeds) of a jog from `here`, every check but the
    interlocks made (ValueError for a bad request)."""
    end = goal(here, delta_mm, target_mm)
    if speed_mm_s is not None and not speed_mm_s >= MIN_JOG_SPEED_MM_S:
        raise ValueError(f"speed_mm_s must be at least {MIN_JOG_SPEED_MM_S} mm/s")
    steps = legs(here, end)
    speeds = [leg_speed(mo, speed_mm_s, kind) for kind, _ in steps]
    check_duration(mo, here, steps, speeds, max_motion_s)
    return end, steps, speeds
