"""What the sensors see over one motion of the executor (twin.executor): each
tool's beam switches along a move in xy (closed form on the chord between the
true ends), or at height along a vertical move (twin.vertical); the sniffer's
hole edges along the move; what the spot reads at rest after a vertical move;
and the same switches retimed by a shorter profile on the same line (a motion
the controller braked). The readings are latched through the executor
(`Executor.latch`: latency, an injected dropped reading), so every motion,
interactive or a campaign's, senses here."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from . import motion
from .chords import at_rest, chord, reaches_box
from .hits import Latched, timing
from .prism import beam_reach, is_prism, vertical_switch
from .sensors import BeamHits, beam_events, level_noise, sniff_events, spot_reading
from .state import TOOL_SNIFFER, tool_offset, tool_radius_at, tool_section, tool_tip_z, tools_on
from .truth import beam_normals
from .vertical import vertical_levels, vertical_switches

# `ex` below is the executor (twin.executor.Executor), which imports this module: it is not
# imported back, not even for its type (the house's layering has no import cycle).


@dataclass
class Sense:
    """A segment's sensor events: per tool (hits, latched readings) over the beams, and the sniffer's."""

    beams: dict
    sniff: tuple | None
    whole: bool = True  # the hits end where the segment does (not a longer line's, retimed)


def retime(sensed: Sense, seg: motion.Segment) -> Sense:
    """The same switches on the same line, timed by another profile (latencies kept)."""
    def one(pair):
        h, lat = pair

        @cache
        def solve(g=None):
            s, t, tl, _ = (lat.s, lat.t, lat.t_latch, None) if g is None else lat.of(g)
            return timing(seg, s, tl - t)
        return h, Latched(lat.valid, solve)
    return Sense({k: one(v) for k, v in sensed.beams.items()}, None if sensed.sniff is None else one(sensed.sniff),
                 whole=False)


def sense(ex, module: int, seg: motion.Segment, p1: np.ndarray) -> Sense:
    """Sensor events of a segment; p1 (B, 2) is the module axis's true end."""
    m, st = ex.model, ex.st
    p0 = st.p_true[:, module]
    beams, sniff = {}, None
    xy_move = bool(seg.u[:, :2].any())  # (any non-zero, as != 0: NaN counts, -0.0 does not)
    for tool in tools_on(m, module):
        off = tool_offset(m, ex.truth, st, tool)
        tip0 = tool_tip_z(m, st, tool, seg.r0[:, 2])
        tip1 = tool_tip_z(m, st, tool, seg.r1[:, 2])
        if xy_move:
            ch = chord(p0[:, None], p1[:, None], off, seg.r0[:, None, :2], seg.r1[:, None, :2])
            rad = beam_reach(m, ex.truth, st, tool, m.beam_z_mm - tip0) if m.polygon else \
                tool_radius_at(m, st, tool, m.beam_z_mm - tip0)
            widest = rad if rad.ndim == 1 else rad.max(axis=(1, 2))
            near = (widest > 0) & near_beams(ex, ch, widest)
            if rad.ndim > 1:
                near = near[:, None, None]
            if np.any(near) or np.any(st.blocked[:, tool]):
                h = beam_events(ex.truth, module, off, ch, np.where(near, rad, 0.0), st.blocked[:, tool],
                                st.beam_noise[:, tool], m.beam_half_hyst_mm, ex.sig_beam, ex.rng)
                beams[tool] = (h, ex.latch(seg, lambda g, h=h: h.solved(g)[:, 0], h.valid[:, 0]))
            if tool == TOOL_SNIFFER:
                ok = ex.in_range(seg.r0[:, 2])
                if np.any(ok):
                    hs = sniff_events(ex.truth, module, off, ch, ex.hole_shape(), st.sniff, st.sniff_noise,
                                      ok, m.sniff_half_hyst_mm, ex.sig_sniff, ex.rng)
                    sniff = (hs, ex.latch(seg, lambda g, hs=hs: hs.solved(g)[:, 0], hs.valid[:, 0]))
        else:
            beams[tool] = z_beams(ex, module, tool, seg, off, tip0, tip1)
    return Sense(beams, sniff)


def near_beams(ex, ch, rad: np.ndarray) -> np.ndarray:
    """Whether a chord's swept box (widened by the tool radius) reaches the
    beams' span between their heads: beams are only light between emitter
    and receiver, so nowhere else can a tool break one."""
    cb = ex.sc.crossbeam
    cx, hx = cb.aperture_center_x_mm, cb.keepout_half_x_mm
    ylo, yhi = cb.keepout_y_mm
    return reaches_box(ch.p0, ch.w, ch.length, rad, cx - hx, cx + hx, ylo, yhi)


def z_beams(ex, module, tool, seg, off, tip0, tip1):
    """A vertical move: the tool's section at beam height changes with its tip
    height (flat tip, 45 deg chamfer); the switch height is closed form (twin.vertical)."""
    m, st = ex.model, ex.st
    p = st.p_true[:, module] + st.eps[:, module] + off
    n = beam_normals(ex.truth)
    # each switch draws the next level's noise afresh (a make's level is drawn at the break)
    fresh = level_noise(ex.rng, (st.batch, 3, 2), ex.sig_beam)
    pend = st.beam_noise[:, tool]
    rad, cham = tool_section(m, st, tool)
    prism = is_prism(m, st, tool)
    # beams are light only between their heads (as for a move in xy, `near_beams`)
    light = near_beams(ex, at_rest(p), np.where(prism, m.peg_circumradius_mm, rad) if prism.any() else rad)
    if not light.any() and not st.blocked[:, tool].any():
        # nowhere near the light, and holding no beam: nothing switches (the draws above are kept)
        none = np.zeros((st.batch, 3, 2), dtype=bool)
        hits = BeamHits(np.zeros((st.batch, 1, 3, 2)), none[:, None], none[:, None, :, 0], pend[:, None],
                        fresh[:, None])
        return hits, ex.latch(seg, lambda g: hits.raw[:, 0] if g is None else hits.raw[:, 0, g], none)
    g_signed, level, h_sw, reach = vertical_levels(n, ex.truth.beam_point, p, pend, m.beam_half_hyst_mm,
                                                   rad, cham)
    if prism.any():  # its reach on the side its axis is, vertex by vertex
        h_p, reach_p = vertical_switch(m, ex.truth, st, g_signed, cham, level)
        h_sw = np.where(prism[:, None, None], h_p, h_sw)
        reach = np.where(prism[:, None, None], reach_p, reach)
    reach = reach & light[:, None, None]
    s, valid, ends, end_noise = vertical_switches(h_sw, reach, m.beam_z_mm - tip0, m.beam_z_mm - tip1,
                                                  st.blocked[:, tool], seg.length, fresh, pend)
    hits = BeamHits(s[:, None], valid[:, None], ends[:, None], end_noise[:, None], fresh[:, None])
    return hits, ex.latch(seg, lambda g: s if g is None else s[:, g], valid)


def static_sniff(ex, module: int) -> None:
    """After a vertical move: what the spot reads where it now stands (out of
    its standoff range it reads nothing, taken as SURFACE)."""
    st, m = ex.st, ex.model
    ok = ex.in_range(st.r[:, module, 2])
    p = st.p_true[:, module] + st.eps[:, module] + ex.truth.sniffer_offset
    shape = ex.hole_shape()
    d = shape.distance(p, ex.truth.holes)
    fresh = level_noise(ex.rng, d.shape, ex.sig_sniff)  # a switch draws the next level
    st.sniff, st.sniff_noise = spot_reading(d, st.sniff, st.sniff_noise, ok, float(shape.r_eff),
                                            m.sniff_half_hyst_mm, fresh)
