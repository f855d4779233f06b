"""Interlocks: a planned straight move is checked against the cell's geometry
before anything moves. Checks use true positions (the physical question is
whether parts would meet); the refusal names what would have been hit."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit

from .compiled import nclip, nmax, nmin
from .errors import InterlockError
from .model import MODULES, CellModel
from .state import TOOL_NAMES, CellState, tool_offset, tool_tip_z, tools_on
from .truth import CellTruth


def _fmt(p) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ") mm"


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


#: refuse(mask, reason): stop the trials in mask for `reason` (a campaign goes on with the others)
Refuse = Callable[[np.ndarray, str], None]


def _raise(mask: np.ndarray, reason: str, message, refuse: Refuse | None) -> None:
    if not mask.any():
        return
    i = _first(mask)
    if refuse is not None:
        refuse(mask, reason)
        return
    n = int(mask.sum())
    extra = f" (in {n} of {mask.size} trials)" if mask.size > 1 else ""
    raise InterlockError(message(i) + extra)


def check_move(model: CellModel, truth: CellTruth, state: CellState, module: int,
               r0: np.ndarray, r1: np.ndarray, p1: np.ndarray, skip: frozenset[str] = frozenset(),
               refuse: Refuse | None = None) -> None:
    """Refuse a straight move r0 -> r1 (B, 3) of `module`: raise InterlockError,
    or, given `refuse`, hand it the trials that would hit and the reason (a short
    name of what they would hit). Trials already refused (state.refused) are not
    checked. p1 (B, 2) is the module axis's true position at r1 (its start is in
    the state). `skip` names checks a dedicated step handles itself ("plate", "tray")."""
    live = state.running
    sc = model.scenario
    name = MODULES[module]
    half = 0.5 * sc.modules.footprint_mm
    sx, sy = sc.platen.size_x_mm, sc.platen.size_y_mm
    zlo, zhi = sc.modules.z_min_mm, sc.modules.z_max_mm
    other = 1 - module
    p0 = state.p_true[:, module]
    gap = sc.modules.margin_mm
    z_out, off, hit = _module_hits(live, r1, p0, p1, state.p_true[:, other], state.eps[:, other], zlo - 1e-9,
                                   zhi + 1e-9, half, sx - half, sy - half, gap)
    _raise(z_out, "z travel", lambda i: f"{name}: z {r1[i, 2]:.3f} mm is outside its travel [{zlo}, {zhi}] mm",
           refuse)
    _raise(off, "off the platen",
           lambda i: f"{name}: target {_fmt(r1[i, :2])} would put its {sc.modules.footprint_mm} mm "
                     f"footprint off the {sx} x {sy} mm platen", refuse)
    # footprint collision: swept box of the mover against the other module, with margin
    _raise(hit, "module footprints",
           lambda i: f"{name}: move to {_fmt(r1[i, :2])} would bring its footprint within "
                     f"{gap} mm of the {MODULES[other]} module at {_fmt(state.r[i, other, :2])}", refuse)
    for tool in tools_on(model, module):
        _check_tool(model, truth, state, tool, r0, r1, p0, p1, skip, live, refuse)


@njit(cache=True)
def _module_hits(live, r1, p0, p1, p_other, eps_other, zlo, zhi, half, xhi, yhi, gap):
    """Per running trial, a module's move r1 (B, 3), its axis truly p0 -> p1 (B, 2):
    (z outside its travel [zlo, zhi], target footprint off the platen (its centre
    outside [half, xhi] x [half, yhi]), the swept footprint box within `gap` of
    the other module's, centred truly at p_other + eps_other). numpy's arithmetic in its order."""
    n = r1.shape[0]
    z_out, off, hit = np.empty(n, np.bool_), np.empty(n, np.bool_), np.empty(n, np.bool_)
    for i in range(n):
        z = r1[i, 2]
        z_out[i] = live[i] and ((z < zlo) or (z > zhi))
        x, y = p1[i, 0], p1[i, 1]
        off[i] = live[i] and ((x < half) or (y < half) or (x > xhi) or (y > yhi))
        both = live[i]
        for a in range(2):
            o = p_other[i, a] + eps_other[i, a]
            lo, hi = nmin(p0[i, a], p1[i, a]) - half, nmax(p0[i, a], p1[i, a]) + half
            both = both and (lo < o + half + gap) and (hi > o - half - gap)
        hit[i] = both
    return z_out, off, hit


def _check_tool(model, truth, state, tool, r0, r1, p0, p1, skip, live, refuse) -> None:
    sc = model.scenario
    cb = sc.crossbeam
    name = TOOL_NAMES[tool]
    off = tool_offset(model, truth, state, tool)
    za = tool_tip_z(model, state, tool, r0[:, 2])
    zb = tool_tip_z(model, state, tool, r1[:, 2])
    fx = sc.fixture
    ylo, yhi = cb.keepout_y_mm
    cx, hx, ap = cb.aperture_center_x_mm, cb.keepout_half_x_mm, cb.aperture_half_width_mm
    hs = np.asarray(fx.plate_half_size_mm, dtype=float)
    heads, zmin, xmin, xmax, plate, tray, zrest = _tool_hits(
        live, p0, p1, off, za, zb, cb.head_clear_z_mm, ylo, yhi, cx, hx, ap, truth.plate_centre, hs,
        fx.plate_top_mm - 1e-9, "plate" not in skip, truth.bin_pick, TRAY_HALF_MM, sc.bin.tray_top_mm - 1e-9,
        "tray" not in skip)
    # cross-beam heads: below head height inside the keepout, only within the aperture
    _raise(heads, "cross-beam heads", lambda i: f"{name} tip at z {zmin[i]:.1f} mm would hit the cross-beam heads: "
                          f"below {cb.head_clear_z_mm} mm it must stay within {ap} mm of x = {cx} mm "
                          f"(path x {xmin[i]:.2f}..{xmax[i]:.2f} mm)", refuse)
    # fixture plate: no tool below its top over the plate (insertion is its own step)
    _raise(plate, "fixture plate", lambda i: f"{name} tip would go down to z {zrest[i]:.2f} mm over the fixture "
                          f"plate (top at {fx.plate_top_mm} mm); only an insertion goes below it", refuse)
    # parts tray: only a pick goes below its top
    _raise(tray, "parts tray", lambda i: f"{name} tip would go down to z {zrest[i]:.2f} mm into the parts tray "
                          f"(top at {sc.bin.tray_top_mm} mm); only a pick goes below it", refuse)


#: the parts tray's half size about the pick point, mm
TRAY_HALF_MM = 30.0


@njit(cache=True)
def _tool_hits(live, p0, p1, off, za, zb, head_z, ylo, yhi, cx, hx, ap, centre, hs, plate_top, plate_on, pick,
               tray_half, tray_top, tray_on):
    """Per running trial (`live`), a tool at `off` (B, 2) from its module's axis, the
    axis truly moving p0 -> p1 (B, 2), its tip heights za -> zb: (hits the
    cross-beam heads, its lowest tip z, the path's x span through the keepout
    (xmin, xmax), goes below the plate's top over the plate (if `plate_on`),
    below the tray's top over the tray (if `tray_on`), the lowest tip z for those
    two: inf for a vertical move that rises, which hits nothing new). numpy's
    arithmetic in its order."""
    n = p0.shape[0]
    heads, plate, tray = np.empty(n, np.bool_), np.empty(n, np.bool_), np.empty(n, np.bool_)
    zmin, xmin, xmax, zrest = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        a0, a1, b0, b1 = p0[i, 0] + off[i, 0], p0[i, 1] + off[i, 1], p1[i, 0] + off[i, 0], p1[i, 1] + off[i, 1]
        z = nmin(za[i], zb[i])
        # cross-beam heads: below head height inside the keepout, only within the aperture
        dy = b1 - a1
        if dy != 0:
            t_lo, t_hi = (ylo - a1) / dy, (yhi - a1) / dy
            t0, t1 = nclip(nmin(t_lo, t_hi), 0.0, 1.0), nclip(nmax(t_lo, t_hi), 0.0, 1.0)
            inside_y = t1 > t0
        else:
            t0, t1 = 0.0, 1.0
            inside_y = (a1 > ylo) and (a1 < yhi)
        xa, xb = a0 + (b0 - a0) * t0, a0 + (b0 - a0) * t1
        lo_x, hi_x = nmin(xa, xb), nmax(xa, xb)
        in_keep = (hi_x > cx - hx) and (lo_x < cx + hx)
        outside_ap = (lo_x < cx - ap) or (hi_x > cx + ap)
        heads[i] = live[i] and (z < head_z) and inside_y and in_keep and outside_ap
        zmin[i], xmin[i], xmax[i] = z, lo_x, hi_x
        # fixture plate and tray: a vertical move that rises hits nothing new
        zr = np.inf if (zb[i] >= za[i]) and (a0 == b0) and (a1 == b1) else z
        lo0, lo1, hi0, hi1 = nmin(a0, b0), nmin(a1, b1), nmax(a0, b0), nmax(a1, b1)
        over = (hi0 > centre[i, 0] - hs[0]) and (lo0 < centre[i, 0] + hs[0]) and \
            (hi1 > centre[i, 1] - hs[1]) and (lo1 < centre[i, 1] + hs[1])
        plate[i] = plate_on and live[i] and over and zr < plate_top
        over = (hi0 > pick[i, 0] - tray_half) and (lo0 < pick[i, 0] + tray_half) and \
            (hi1 > pick[i, 1] - tray_half) and (lo1 < pick[i, 1] + tray_half)
        tray[i] = tray_on and live[i] and over and zr < tray_top
        zrest[i] = zr
    return heads, zmin, xmin, xmax, plate, tray, zrest
