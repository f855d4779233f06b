"""The spiral motion (Algorithm 2, step 3, as the executor runs it): the
sniffer follows an Archimedean polyline at search speed from a centre until
its spot reads HOLE, and stops there.

The polyline is the strategy's (`twin.search`); this module is the executor's
side of it, like `Executor.move_until`: it checks the search box against the
interlocks, solves every chord with the same closed-form sniffer kernel as any
move (`twin.sensors.first_entry`), but only on a short window of chords that
the geometry allows, so a 100,000-trial campaign does not solve hundreds of
chords per trial; then it times, paces, commits and emits."""

from __future__ import annotations

import numpy as np

from . import motion
from .chords import chord
from .events import Interrupted, Path, Switch, mm
from .executor import Executor, take
from .holeshape import hole_shape
from .interlocks import check_move
from .model import MODULES
from .sensors import first_entry
from .state import TOOL_SNIFFER, tool_offset
from .truth import true_xy


def spiral(ex: Executor, module: int, centre: np.ndarray, verts: np.ndarray, cat: str,
           active: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Archimedean spiral search from `centre` (B, 2) at search speed until the
    sniffer reads HOLE; stops there. Only trials in `active` search. Returns
    (reads HOLE now, saw a HOLE switch) per trial: a chord that grazes the
    edge can read HOLE and, braking, SURFACE again."""
    mo = ex.sc.motion
    st = ex.st
    reach = float(np.max(np.abs(verts)))
    for corner in ([1, 1], [1, -1], [-1, 1], [-1, -1]):  # the search box must be clear
        r1 = st.r[:, module].copy()
        r1[:, :2] = centre + np.asarray(corner) * reach
        check_move(ex.model, ex.truth, st, module, st.r[:, module], r1,
                   true_xy(ex.truth, module, r1[:, :2]), refuse=ex._refuser())
    found = (st.sniff >= 0) | ~ex.moving(module) | (np.zeros(st.batch, bool) if active is None else ~active)
    todo = np.flatnonzero(~found)
    if todo.size == 0:
        return st.sniff >= 0, np.zeros(st.batch, bool)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(verts, axis=0), axis=1))])
    total = cum[-1]
    n_seg = len(verts) - 1
    hit_sigma, hole_hit = _spiral_hits(ex, module, centre, verts, cum, todo)
    hit = np.isfinite(hit_sigma)
    # time along the polyline: one trapezoid over its arc length
    b = st.batch
    prof = motion.plan(np.zeros((b, 3)), np.tile([total, 0.0, 0.0], (b, 1)), mo.search_speed_mm_s,
                       mo.xy_accel_mm_s2)
    t_sw = motion.t_at(prof, np.where(hit, hit_sigma, total))
    t_latch = np.where(hit, t_sw + ex.rng.uniform(*ex.lat, b), prof.duration)
    sig_latch = np.minimum(motion.s_at(prof, t_latch), total)
    t0 = st.clock[:, module].copy()
    seg_i = np.clip(np.searchsorted(cum, sig_latch, side="right") - 1, 0, n_seg - 1)
    frac = (sig_latch - cum[seg_i]) / np.maximum(cum[seg_i + 1] - cum[seg_i], 1e-12)
    pos = centre + verts[seg_i] + (verts[seg_i + 1] - verts[seg_i]) * frac[:, None]
    if ex.sink is not None:
        _emit_spiral(ex, module, centre, verts, cum, prof, t0, sig_latch, hit, t_sw, t_latch, hole_hit, pos)
    st.r[:, module, :2] = np.where(hit[:, None], pos, st.r[:, module, :2])
    st.r[:, module, :2] = np.where(~hit[:, None] & ~found[:, None], centre + verts[-1], st.r[:, module, :2])
    st.p_true[:, module] = true_xy(ex.truth, module, st.r[:, module, :2])
    dt = np.where(found, 0.0, t_latch)
    st.clock[:, module] = t0 + dt
    ex.spent[cat] += dt
    st.sniff = np.where(hit, hole_hit, st.sniff)
    try:
        ex._pace(st.clock[:, module])
    except Interrupted as stop:  # stopped on the spiral: where it was then, before or after the edge
        t = min(max(stop.t_s, float(t0[0])), float(st.clock[0, module]))
        sig = float(motion.s_at(prof, np.array([t - t0[0]]))[0])
        k = int(np.clip(np.searchsorted(cum, sig, side="right") - 1, 0, n_seg - 1))
        f = (sig - cum[k]) / max(cum[k + 1] - cum[k], 1e-12)
        st.r[0, module, :2] = centre[0] + verts[k] + (verts[k + 1] - verts[k]) * f
        st.p_true[:, module] = true_xy(ex.truth, module, st.r[:, module, :2])
        if not (hit[0] and t >= float(t0[0] + t_sw[0])):
            st.sniff[:] = -1
        ex.spent[cat] += t - st.clock[:, module]
        st.clock[:, module] = t
        ex.stopped(module, t)
    # brake along the chord the spot was on
    here = st.r[:, module].copy()
    v = np.where(hit, motion.speed_at_s(prof, sig_latch), 0.0)
    dirn = verts[seg_i + 1] - verts[seg_i]
    dirn = dirn / np.maximum(np.linalg.norm(dirn, axis=1, keepdims=True), 1e-12)
    end = here.copy()
    end[:, :2] += dirn * (v**2 / (2 * mo.xy_accel_mm_s2))[:, None]
    ex.brake(module, here, end, v, cat)
    return st.sniff >= 0, hit


def _spiral_hits(ex: Executor, module, centre, verts, cum, todo):
    """Where along the spiral each trial's spot first reads HOLE: arc length
    (nan: never) and hole. The exact kernel runs only on a short window of
    chords; the window starts at the first vertex that comes within
    r_eff + margin of a hole placed by the local affine platen map, so no
    earlier chord can reach the hole (the margin covers the map's bend, the
    level noise and a chord's sag)."""
    st, tr_all = ex.st, ex.truth
    sg = ex.sc.strategy
    b = st.batch
    hit_sigma = np.full(b, np.nan)
    hole_hit = np.full(b, -1)
    off = tool_offset(ex.model, tr_all, st, TOOL_SNIFFER)
    n_seg = len(verts) - 1
    # the holes in this trial's reported frame, by the platen map linearized at the centre
    c = centre[todo]
    tr = take(tr_all, todo)
    h = 1e-2
    p_c = true_xy(tr, module, c)
    jx = (true_xy(tr, module, c + [h, 0]) - p_c) / h
    jy = (true_xy(tr, module, c + [0, h]) - p_c) / h
    det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
    d = tr.holes - (p_c + off[todo])[:, None]  # (A, H, 2)
    rel = np.stack([(jy[:, None, 1] * d[..., 0] - jy[:, None, 0] * d[..., 1]) / det[:, None],
                    (-jx[:, None, 1] * d[..., 0] + jx[:, None, 0] * d[..., 1]) / det[:, None]], axis=-1)
    shape = hole_shape(ex.model, tr_all)
    reach = shape.reach + 0.1 + 0.5 * sg.spiral_step_mm
    vnorm = np.linalg.norm(verts, axis=1)  # grows along the spiral
    dist = np.linalg.norm(rel, axis=-1)  # (A, H)
    # only holes within the spiral's reach can be found: keep those, nearest first
    n_keep = max(1, int((dist < vnorm[-1] + reach).sum(axis=1).max()))
    near = np.argsort(dist, axis=1)[:, :n_keep]
    rel = np.take_along_axis(rel, near[..., None], axis=1)
    dist = np.take_along_axis(dist, near, axis=1)
    in_reach = dist < vnorm[-1] + reach
    # no vertex nearer the centre than (hole distance - reach) can see that hole
    start = np.searchsorted(vnorm, np.where(in_reach, dist, np.inf).min(axis=1) - reach)
    window, cols = 8, 128
    while todo.size:
        # first candidate vertex at or after `start`, scanning column blocks per trial
        cand = np.full(todo.size, -1)
        c0 = start.copy()
        while True:
            open_ = np.flatnonzero((cand < 0) & (c0 <= n_seg))
            if open_.size == 0:
                break
            j = np.minimum(c0[open_, None] + np.arange(cols)[None], n_seg)  # (O, C)
            v = verts[j]
            dd = np.full(j.shape, np.inf)
            for hh_ in np.flatnonzero(in_reach[open_].any(axis=0)):
                q = np.where(in_reach[open_, hh_, None], 0.0, np.inf)
                dd = np.minimum(dd, np.sum((v - rel[open_, None, hh_]) ** 2, axis=-1) + q)
            ok = dd < reach**2
            anyc = ok.any(axis=1)
            cand[open_[anyc]] = j[anyc, np.argmax(ok[anyc], axis=1)]
            c0[open_] += cols
        live = cand >= 0
        todo, start, cand, rel, in_reach = todo[live], start[live], cand[live], rel[live], in_reach[live]
        if todo.size == 0:
            break
        k0 = np.clip(np.maximum(cand - 1, start), 0, n_seg - 1)
        idx = np.minimum(k0[:, None] + np.arange(window + 1)[None], n_seg)  # (A, W + 1)
        rv = centre[todo][:, None, :] + verts[idx]
        tr = take(tr_all, todo)
        pv = true_xy(tr, module, rv)
        ch = chord(pv[:, :-1], pv[:, 1:], off[todo], rv[:, :-1], rv[:, 1:])
        got, kk, hh, s_hit, after = first_entry(tr, module, off[todo], ch, hole_shape(ex.model, tr),
                                                 st.sniff_noise[todo], ex.model.sniff_half_hyst_mm,
                                                 ex.sig_sniff, ex.rng)
        sel = todo[got]
        hit_sigma[sel] = cum[idx[got, kk[got]]] + s_hit[got]
        hole_hit[sel] = hh[got]
        st.sniff_noise[sel, hh[got]] = after[got]
        more = ~got & (k0 + window < n_seg)
        todo, start, rel, in_reach = todo[more], (k0 + window)[more], rel[more], in_reach[more]
    return hit_sigma, hole_hit


def _emit_spiral(ex: Executor, module, centre, verts, cum, prof, t0, sig_latch, hit, t_sw, t_latch, hole, pos):
    last = int(np.searchsorted(cum, sig_latch[0], side="right"))
    z = float(ex.st.r[0, module, 2])
    pts = [list(centre[0] + v) + [z] for v in verts[:last]] + [list(pos[0]) + [z]]
    ex.emit(Path(float(t0[0]), MODULES[module], "spiral", points_mm=[mm(p) for p in pts],
                 times_s=[float(t0[0] + motion.t_at(prof, np.array([c]))[0]) for c in cum[:last]]
                 + [float(t0[0] + t_latch[0])]))
    if hit[0]:
        ex.emit(Switch(float(t0[0] + t_sw[0]), MODULES[module], sensor="sniffer", state="hole", tool="sniffer",
                       latched_t_s=float(t0[0] + t_latch[0]), latched_mm=mm(pos[0]), hole=int(hole[0])))
