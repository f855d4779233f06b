"""Interlocks: a planned straight move is checked against the cell's geometry
before anything moves. Checks use true positions (the physical question is
whether parts would meet); the refusal names what would have been hit."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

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
    i = _first(mask)
    if i is None:
        return
    if refuse is not None:
        refuse(mask, reason)
        return
    n = int(mask.sum())
    extra = f" (in {n} of {mask.size} trials)" if mask.size > 1 else ""
    raise InterlockError(message(i) + extra)


def _both(x: np.ndarray) -> np.ndarray:
    """(B,) both of x's last axis (B, 2): what np.all(x, axis=1) says, without a reduction."""
    return x[:, 0] & x[:, 1]


def check_move(model: CellModel, truth: CellTruth, state: CellState, module: int,
               r0: np.ndarray, r1: np.ndarray, p1: np.ndarray, skip: frozenset[str] = frozenset(),
               refuse: Refuse | None = None) -> None:
    """Refuse a straight move r0 -> r1 (B, 3) of `module`: raise InterlockError,
    or, given `refuse`, hand it the trials that would hit and the reason (a short
    name of what they would hit). Trials already refused (state.refused) are not
    checked. p1 (B, 2) is the module axis's true position at r1 (its start is in
    the state). `skip` names checks a dedicated step handles itself ("plate", "tray")."""
    live = state.refused == ""

    def _raise_live(mask, reason, message):
        _raise(mask & live, reason, message, refuse)

    sc = model.scenario
    name = MODULES[module]
    half = 0.5 * sc.modules.footprint_mm
    sx, sy = sc.platen.size_x_mm, sc.platen.size_y_mm
    zlo, zhi = sc.modules.z_min_mm, sc.modules.z_max_mm
    z1 = r1[:, 2]
    _raise_live((z1 < zlo - 1e-9) | (z1 > zhi + 1e-9), "z travel",
                lambda i: f"{name}: z {z1[i]:.3f} mm is outside its travel [{zlo}, {zhi}] mm")
    p0 = state.p_true[:, module]
    off = (p1 < half) | (p1 > np.array([sx, sy]) - half)
    _raise_live(off[:, 0] | off[:, 1], "off the platen",
                lambda i: f"{name}: target {_fmt(r1[i, :2])} would put its {sc.modules.footprint_mm} mm "
                     f"footprint off the {sx} x {sy} mm platen")
    # footprint collision: swept box of the mover against the other module, with margin
    other = 1 - module
    po = state.p_true[:, other] + state.eps[:, other]
    lo = np.minimum(p0, p1) - half
    hi = np.maximum(p0, p1) + half
    gap = sc.modules.margin_mm
    hit = _both((lo < po + half + gap) & (hi > po - half - gap))
    _raise_live(hit, "module footprints",
                lambda i: f"{name}: move to {_fmt(r1[i, :2])} would bring its footprint within "
                          f"{gap} mm of the {MODULES[other]} module at {_fmt(state.r[i, other, :2])}")
    for tool in tools_on(model, module):
        _check_tool(model, truth, state, module, tool, r0, r1, p0, p1, skip, _raise_live)


def _check_tool(model, truth, state, module, tool, r0, r1, p0, p1, skip, _raise) -> None:
    sc = model.scenario
    cb = sc.crossbeam
    name = TOOL_NAMES[tool]
    off = tool_offset(model, truth, state, tool)
    a = p0 + off
    b = p1 + off
    za = tool_tip_z(model, state, tool, r0[:, 2])
    zb = tool_tip_z(model, state, tool, r1[:, 2])
    zmin = np.minimum(za, zb)
    # cross-beam heads: below head height inside the keepout, only within the aperture
    low = zmin < cb.head_clear_z_mm
    ylo, yhi = cb.keepout_y_mm
    cx, hx, ap = cb.aperture_center_x_mm, cb.keepout_half_x_mm, cb.aperture_half_width_mm
    dy = b[:, 1] - a[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo = np.where(dy != 0, (ylo - a[:, 1]) / dy, -np.inf)
        t_hi = np.where(dy != 0, (yhi - a[:, 1]) / dy, np.inf)
    t0 = np.clip(np.minimum(t_lo, t_hi), 0, 1)
    t1 = np.clip(np.maximum(t_lo, t_hi), 0, 1)
    inside_y = np.where(dy != 0, t1 > t0, (a[:, 1] > ylo) & (a[:, 1] < yhi))
    t0 = np.where(dy != 0, t0, 0.0)
    t1 = np.where(dy != 0, t1, 1.0)
    xa = a[:, 0] + (b[:, 0] - a[:, 0]) * t0
    xb = a[:, 0] + (b[:, 0] - a[:, 0]) * t1
    xmin, xmax = np.minimum(xa, xb), np.maximum(xa, xb)
    in_keep = (xmax > cx - hx) & (xmin < cx + hx)
    outside_ap = (xmin < cx - ap) | (xmax > cx + ap)
    hit = low & inside_y & in_keep & outside_ap
    _raise(hit, "cross-beam heads", lambda i: f"{name} tip at z {zmin[i]:.1f} mm would hit the cross-beam heads: below "
                          f"{cb.head_clear_z_mm} mm it must stay within {ap} mm of x = {cx} mm "
                          f"(path x {xmin[i]:.2f}..{xmax[i]:.2f} mm)")
    # fixture plate and tray: a vertical move that rises hits nothing new
    zmin = np.where((zb >= za) & _both(a == b), np.inf, zmin)
    # fixture plate: no tool below its top over the plate (insertion is its own step)
    fx = sc.fixture
    centre = truth.plate_centre
    hs = np.asarray(fx.plate_half_size_mm)
    lo_box = np.minimum(a, b)
    hi_box = np.maximum(a, b)
    over = _both((hi_box > centre - hs) & (lo_box < centre + hs))
    hit = over & (zmin < fx.plate_top_mm - 1e-9) & ("plate" not in skip)
    _raise(hit, "fixture plate", lambda i: f"{name} tip would go down to z {zmin[i]:.2f} mm over the fixture plate "
                          f"(top at {fx.plate_top_mm} mm); only an insertion goes below it")
    # parts tray: only a pick goes below its top
    tray_half = 30.0
    over = _both((hi_box > truth.bin_pick - tray_half) & (lo_box < truth.bin_pick + tray_half))
    hit = over & (zmin < sc.bin.tray_top_mm - 1e-9) & ("tray" not in skip)
    _raise(hit, "parts tray", lambda i: f"{name} tip would go down to z {zmin[i]:.2f} mm into the parts tray "
                          f"(top at {sc.bin.tray_top_mm} mm); only a pick goes below it")
