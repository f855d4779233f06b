"""The closed-form beam and sniffer switching kernels against an independent,
slow reference.

The reference samples the exact true tool path (`truth.true_xy` of the
reported line, plus the tool offset) every 0.1 um of reported path, computes
the distance to each beam line (resp. hole axis) there, and runs the sensor's
hysteresis state machine over the samples with noiseless levels:

    beam:    break at |g| <= rad - half_hyst,   make  at |g| >= rad + half_hyst
    sniffer: enter at  d  <= r_eff - half_hyst, leave at  d  >= r_eff + half_hyst

(level noise sigma = 0 and pending noise noise0 = 0, so the kernel uses the
same levels). A switch lies between the sample before the first one that
satisfies the condition and that sample, so the kernel must agree with the
sample to 0.1 um; bisection of the exact distance function on that bracket
gives the switch to 1e-12 mm, and the kernel's Newton-refined solution must
agree with it to < 0.001 um. Every error term of the default scenario is on
(platen rotation, scale, field, microstepping tooth error, module scale), so
the true path is bent and the chord's closed form alone is not enough.
Units: mm.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from twin import truepath
from twin.chords import chord
from twin.guesses import true_crossing
from twin.model import GRIPPER, SNIFFER, compile_model
from twin.scenario import Scenario, apply_overrides, validate
from twin.sensors import beam_events, first_entry, sniff_events
from twin.state import HELD_PEG, TOOL_HELD, initial_state, level_sigmas, tool_radius_at
from twin.truth import draw, true_xy

STEP = 1e-4  # 0.1 um of reported path between reference samples
NEWTON_TOL = 1e-6  # 0.001 um
SAMPLE_TOL = STEP + 1e-9
B = 3


def take(truth, rows):
    """The truth of some trials of the batch (every per-trial array indexed)."""
    return dataclasses.replace(truth, **{f.name: getattr(truth, f.name)[rows] for f in dataclasses.fields(truth)
                                         if isinstance(getattr(truth, f.name), np.ndarray)})


def spiral_polyline(pitch, r_max, step):
    """Vertices of an Archimedean spiral r = pitch theta / 2 pi, about `step` apart."""
    theta = [0.0]
    while pitch * theta[-1] / (2 * np.pi) < r_max:
        r = pitch * theta[-1] / (2 * np.pi)
        theta.append(theta[-1] + step / max(r, step))
    th = np.array(theta)
    r = pitch * th / (2 * np.pi)
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=1)


def scenario(**overrides) -> Scenario:
    return validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), overrides))


@pytest.fixture(scope="module")
def cell():
    model = compile_model(scenario())
    truth = draw(model, np.random.default_rng(20240611), B)
    return model, truth


# ---- the reference -------------------------------------------------------------------
def sample_path(truth, module, offset, verts):
    """Dense samples of one trial's polyline: list of (s (N,), true tool xy (N, 2)) per segment."""
    out = []
    for a, b in itertools.pairwise(verts):
        L = np.linalg.norm(b - a)
        u = (b - a) / L if L > 0 else np.zeros(2)
        s = np.append(np.arange(0.0, L, STEP), L)
        p = true_xy(truth, module, (a + u * s[:, None])[None])[0] + offset
        out.append((s, p, a, u, L))
    return out


def scan(x, inside, lo, hi):
    """Hysteresis state machine on samples x: (events [(index, kind)], final state);
    kind 0 = enter (x <= lo), 1 = leave (x >= hi)."""
    events, i = [], 0
    while i < len(x):
        cond = (x[i:] >= hi) if inside else (x[i:] <= lo)
        j = int(np.argmax(cond))
        if not cond[j]:
            break
        i += j
        events.append((i, 1 if inside else 0))
        inside = not inside
    return events, inside


def bisect(f, lo, hi, iters=60):
    flo = f(lo)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


def ref_switches(truth1, module, offset, verts, dist_fns, inside0, lo, hi):
    """For each target t (beam or hole): list of (segment, kind, s_sampled, s_bisected).
    dist_fns[t](p) -> distance (|g| or d) of true tool positions p (N, 2)."""
    segs = sample_path(truth1, module, offset, verts)
    res = []
    for t, dist in enumerate(dist_fns):
        inside = inside0[t]
        evs = []
        for k, (s, p, a, u, _L) in enumerate(segs):
            x = dist(p)
            found, inside = scan(x, inside, lo, hi)
            for i, kind in found:
                level = lo if kind == 0 else hi
                if i == 0:
                    evs.append((k, kind, 0.0, 0.0))
                    continue

                def f(sv, a=a, u=u, level=level, dist=dist):
                    pp = true_xy(truth1, module, (a + u * sv)[None, None])[0, 0] + offset
                    return dist(pp[None])[0] - level

                evs.append((k, kind, s[i], bisect(f, s[i - 1], s[i])))
        res.append(evs)
    return res


def beam_dist(truth1, j):
    th = truth1.beam_angle[0, j]
    n = np.array([-np.sin(th), np.cos(th)])
    q = truth1.beam_point[0, j]
    return lambda p: np.abs((p - q) @ n)


def hole_dist(truth1, h):
    c = truth1.holes[0, h]
    return lambda p: np.linalg.norm(p - c, axis=-1)


def kernel_chord(truth, module, offset, verts):
    """Chords (B, K) of reported polylines verts (B, K + 1, 2), as the executor builds them."""
    pv = true_xy(truth, module, verts)
    return chord(pv[:, :-1], pv[:, 1:], offset, verts[:, :-1], verts[:, 1:])


def kernel_list(s, valid):
    """Kernel events of one trial and target: [(segment, kind, s)] in path order."""
    out = []
    for k in range(s.shape[0]):
        for kind in (0, 1):
            if valid[k, kind]:
                out.append((k, kind, s[k, kind]))
    return out


def compare(kern, ref, sample_tol=SAMPLE_TOL, newton_tol=NEWTON_TOL):
    assert [(k, kind) for k, kind, _ in kern] == [(k, kind) for k, kind, _, _ in ref], (kern, ref)
    worst = 0.0
    for (k, kind, s), (_, _, s_smp, s_bis) in zip(kern, ref):
        assert s_smp - sample_tol <= s <= s_smp + 1e-9, (s, s_smp)  # within the sampled bracket
        worst = max(worst, abs(s - s_bis))
        assert abs(s - s_bis) < newton_tol, (k, kind, s, s_bis)
    return worst


def run_beams(model, truth, module, offset, verts, rad, blocked0=None, half_hyst=None):
    hh = model.beam_half_hyst_mm if half_hyst is None else half_hyst
    blocked0 = np.zeros((B, 3), bool) if blocked0 is None else blocked0
    ch = kernel_chord(truth, module, offset, verts)
    hits = beam_events(truth, module, offset, ch, rad, blocked0, np.zeros((B, 3)), hh, 0.0,
                       np.random.default_rng(0))
    worst = 0.0
    for b in range(B):
        t1 = take(truth, np.array([b]))
        ref = ref_switches(t1, module, offset[b], verts[b], [beam_dist(t1, j) for j in range(3)],
                           blocked0[b], rad[b] - hh, rad[b] + hh)
        for j in range(3):
            worst = max(worst, compare(kernel_list(hits.s[b, :, j], hits.valid[b, :, j]), ref[j]))
    return hits, worst


def run_sniff(model, truth, module, offset, verts, hole0=None, half_hyst=None, in_range=None):
    return run_sniff_shape(model, truth, module, offset, verts, hole_dist, model.hole_r_eff_mm, hole0, half_hyst,
                           in_range, with_worst=True)


def run_sniff_shape(model, truth, module, offset, verts, dist_fn, r_eff, hole0=None, half_hyst=None,
                    in_range=None, with_worst=False):
    """The sniffer kernel on the model's holes (round, or a prism's: twin.holeshape) against
    the reference, whose distance of the spot from hole h is dist_fn(truth of one trial, h)."""
    from twin.holeshape import hole_shape
    hh = model.sniff_half_hyst_mm if half_hyst is None else half_hyst
    H = model.n_holes
    hole0 = np.full(B, -1) if hole0 is None else hole0
    ok = np.ones(B, bool) if in_range is None else in_range
    ch = kernel_chord(truth, module, offset, verts)
    hits = sniff_events(truth, module, offset, ch, hole_shape(model, truth), hole0, np.zeros((B, H)), ok, hh, 0.0,
                        np.random.default_rng(0))
    worst = 0.0
    for b in range(B):
        if not ok[b]:
            assert not hits.valid[b].any()
            continue
        t1 = take(truth, np.array([b]))
        ref = ref_switches(t1, module, offset[b], verts[b], [dist_fn(t1, h) for h in range(H)],
                           [hole0[b] == h for h in range(H)], r_eff - hh, r_eff + hh)
        for h in range(H):
            worst = max(worst, compare(kernel_list(hits.s[b, :, h], hits.valid[b, :, h]), ref[h]))
    return (hits, worst) if with_worst else hits


def reported_line(truth, module, offset, p_true_a, p_true_b):
    """Reported vertices (B, 2, 2) whose tool is truly near p_true_a -> p_true_b
    (removes the module's unknown start offset so the path really crosses the target)."""
    from twin.truth import reported_for_true
    ra = reported_for_true(truth, module, p_true_a, offset)
    rb = reported_for_true(truth, module, p_true_b, offset)
    return np.stack([ra, rb], axis=1)


# ---- beams ---------------------------------------------------------------------------
def test_plus_y_pass_all_six_switches(cell):
    model, truth = cell
    off = truth.sniffer_offset
    x = truth.beam_point[:, 1, 0] - truth.b[:, SNIFFER, 0]
    verts = np.stack([np.stack([x, np.full(B, 620.0)], -1), np.stack([x, np.full(B, 700.0)], -1)], axis=1)
    rad = np.full(B, model.sniffer_radius_mm)
    hits, worst = run_beams(model, truth, SNIFFER, off, verts, rad)
    assert hits.valid.all()
    assert not hits.blocked_end.any()
    print(f"+y pass: worst |Newton - bisection| = {worst * 1e6:.2e} nm")


@pytest.mark.parametrize("phi_deg", [15.0, 70.0, 100.0, 160.0, -120.0, 46.0, -31.0])
def test_passes_at_angles(cell, phi_deg):
    """Straight passes through the N/P crossing at any angle, to the same 0.001 um;
    46 and -31 deg graze N (+40 deg) and P (-35 deg) at 6 and 4 deg, where the
    chord's estimate is ~60 um off along the path (a Newton step with the chord's
    slope, not the path's own, gained only a factor 6 there and missed by 0.002 um)."""
    model, truth = cell
    off = truth.sniffer_offset
    c = truth.beam_point[:, 1]  # the true N/P crossing
    u = np.array([np.cos(np.radians(phi_deg)), np.sin(np.radians(phi_deg))])
    verts = reported_line(truth, SNIFFER, off, c - 60 * u, c + 60 * u)
    hits, _ = run_beams(model, truth, SNIFFER, off, verts, np.full(B, model.sniffer_radius_mm))
    assert hits.valid.all()  # every beam crossed through the crossing region


def test_segment_parallel_to_a_beam(cell):
    """Along beam N, 1 mm from it, blocking it from the start: the 1.5 mm tip
    never remakes N; 2.5 mm away it never breaks. M and P are crossed normally.
    (The comparator switches with the signal's direction, so a tool already
    inside a beam whose sensor says made, a state no motion leads to, stays so.)"""
    model, truth = cell
    off = truth.sniffer_offset
    th = truth.beam_angle[:, 1]
    d = np.stack([np.cos(th), np.sin(th)], -1)
    n = np.stack([-np.sin(th), np.cos(th)], -1)
    for dist, inside in ((1.0, True), (2.5, False)):
        p = truth.beam_point[:, 1] + dist * n
        verts = reported_line(truth, SNIFFER, off, p - 25 * d, p + 20 * d)  # M crossed, not started in
        blocked0 = np.zeros((B, 3), bool)
        blocked0[:, 1] = inside
        hits, _ = run_beams(model, truth, SNIFFER, off, verts, np.full(B, model.sniffer_radius_mm), blocked0)
        assert not hits.valid[:, 0, 1].any()
        assert (hits.blocked_end[:, 0, 1] == inside).all()


def test_pass_that_only_breaks(cell):
    """A +y pass that ends over beam M: M breaks, stays broken (no make), and the
    tool is reported blocking it at the end."""
    model, truth = cell
    off = truth.sniffer_offset
    rad = np.full(B, model.sniffer_radius_mm)
    x = truth.beam_point[:, 1, 0] - truth.b[:, SNIFFER, 0]
    full = np.stack([np.stack([x, np.full(B, 620.0)], -1), np.stack([x, np.full(B, 700.0)], -1)], axis=1)
    h_full, _ = run_beams(model, truth, SNIFFER, off, full, rad)
    mid_m = h_full.s[:, 0, 0].mean(axis=-1)  # over the middle of M
    end = full[:, 0] + np.array([0.0, 1.0]) * mid_m[:, None]
    verts = np.stack([full[:, 0], end], axis=1)
    hits, _ = run_beams(model, truth, SNIFFER, off, verts, rad)
    assert hits.valid[:, 0, 0, 0].all() and not hits.valid[:, 0, 0, 1].any()
    assert hits.blocked_end[:, 0, 0].all()
    np.testing.assert_allclose(hits.s[:, 0, 0, 0], h_full.s[:, 0, 0, 0], atol=1e-9)


def test_consecutive_segments_carry_state(cell):
    """K = 4 consecutive segments in a zig-zag over the beams: the state and the
    switches carry across segments as in one continuous motion."""
    model, truth = cell
    off = truth.sniffer_offset
    c = truth.beam_point[:, 1]
    pts = [c + [-6.0, -20.0], c + [3.0, -11.8], c + [-2.0, 6.0], c + [5.0, -4.0], c + [1.0, 25.0]]
    from twin.truth import reported_for_true
    verts = np.stack([reported_for_true(truth, SNIFFER, p, off) for p in pts], axis=1)
    hits, _ = run_beams(model, truth, SNIFFER, off, verts, np.full(B, model.sniffer_radius_mm))
    assert hits.valid.sum() >= 3 * B  # at least one switch per beam
    # K segments at once agree with the same segments one call at a time
    blocked = np.zeros((B, 3), bool)
    noise = np.zeros((B, 3))
    for k in range(verts.shape[1] - 1):
        ch = kernel_chord(truth, SNIFFER, off, verts[:, k:k + 2])
        one = beam_events(truth, SNIFFER, off, ch, np.full(B, model.sniffer_radius_mm), blocked, noise,
                          model.beam_half_hyst_mm, 0.0, np.random.default_rng(0))
        np.testing.assert_array_equal(one.valid[:, 0], hits.valid[:, k])
        np.testing.assert_allclose(np.where(one.valid[:, 0], one.s[:, 0], 0), np.where(hits.valid[:, k],
                                   hits.s[:, k], 0), atol=1e-12)
        blocked, noise = one.blocked_end[:, 0], one.noise_end[:, 0]


def test_chamfered_tool_below_its_chamfer_height():
    """A peg with a 0.3 mm x 45 deg tip chamfer cut 0.1 mm above its tip: the
    section is 0.2 mm thinner in radius, and the kernel switches at that radius."""
    model = compile_model(scenario(**{"peg.chamfer_mm": 0.3}))
    truth = draw(model, np.random.default_rng(5), B)
    st = initial_state(model, truth, np.random.default_rng(6))
    st.held[:] = HELD_PEG
    st.grasp = np.array([[0.1, -0.2], [0.0, 0.0], [-0.25, 0.05]])
    R = model.peg_radius_mm
    h = np.array([-0.1, 0.0, 0.1, 0.29, 0.3, 2.0])
    got = np.array([tool_radius_at(model, st, TOOL_HELD, np.full(B, x)) for x in h])[:, 0]
    np.testing.assert_allclose(got, [0.0, R - 0.3, R - 0.2, R - 0.01, R, R], atol=1e-12)
    rad = tool_radius_at(model, st, TOOL_HELD, np.full(B, 0.1))
    x = truth.beam_point[:, 1, 0] - truth.b[:, GRIPPER, 0]
    verts = np.stack([np.stack([x, np.full(B, 620.0)], -1), np.stack([x, np.full(B, 700.0)], -1)], axis=1)
    hits, _ = run_beams(model, truth, GRIPPER, st.grasp, verts, rad)
    hits_full, _ = run_beams(model, truth, GRIPPER, st.grasp, verts, np.full(B, R))
    # M's break-make span shrinks by 2 * 0.2 mm / cos(M's tilt against the reported
    # +y, which the platen rotates by phi); the tooth error at the four switch
    # points (amplitude a per axis) moves each span by up to 2 sqrt(2) a
    span = np.diff(hits.s[:, 0, 0], axis=-1)[:, 0]
    span_full = np.diff(hits_full.s[:, 0, 0], axis=-1)[:, 0]
    tilt = truth.beam_angle[:, 0] - truth.phi
    a = model.scenario.modules.tooth_amplitude_um * 1e-3
    np.testing.assert_allclose(span_full - span, 0.4 / np.cos(tilt), atol=4 * np.sqrt(2) * a + 2e-3 * 0.4)


@pytest.mark.parametrize("hyst_um", [3.0, 50.0])
def test_hysteresis_on_reversal(cell, hyst_um):
    """Into beam M and back out the same way: the make happens at |g| = rad + hh,
    2 hh further out than the break at |g| = rad - hh."""
    model, truth = cell
    hh = 0.5 * hyst_um * 1e-3
    off = truth.sniffer_offset
    rad = np.full(B, model.sniffer_radius_mm)
    th = truth.beam_angle[:, 0]
    n = np.stack([-np.sin(th), np.cos(th)], -1)
    q = truth.beam_point[:, 0]
    from twin.truth import reported_for_true
    a = reported_for_true(truth, SNIFFER, q - 4.0 * n, off)
    over = reported_for_true(truth, SNIFFER, q - 0.5 * n, off)  # blocks M
    verts = np.stack([a, over, a], axis=1)
    hits, _ = run_beams(model, truth, SNIFFER, off, verts, rad, half_hyst=hh)
    assert hits.valid[:, 0, 0, 0].all() and not hits.valid[:, 0, 0, 1].any()
    assert hits.valid[:, 1, 0, 1].all() and not hits.valid[:, 1, 0, 0].any()

    def g_at(k, s):
        r = verts[:, k] + (verts[:, k + 1] - verts[:, k]) / np.linalg.norm(
            verts[:, k + 1] - verts[:, k], axis=-1, keepdims=True) * s[:, None]
        p = true_xy(truth, SNIFFER, r) + off
        return np.abs(np.sum(n * (p - q), axis=-1))

    g_break, g_make = g_at(0, hits.s[:, 0, 0, 0]), g_at(1, hits.s[:, 1, 0, 1])
    np.testing.assert_allclose(g_break, rad - hh, atol=1e-9)
    np.testing.assert_allclose(g_make, rad + hh, atol=1e-9)
    np.testing.assert_allclose(g_make - g_break, 2 * hh, atol=2e-9)


def test_newton_is_what_gets_below_a_nanometre(cell, monkeypatch):
    """The same +y pass with the Newton refinement switched off: the chord's
    closed form alone misses the bent path by more than 0.001 um, so the
    comparison above is sensitive to the refinement."""
    model, truth = cell
    monkeypatch.setattr(truepath, "NEWTON_STEPS", 0)  # (every refinement reads it when it runs)
    off = truth.sniffer_offset
    x = truth.beam_point[:, 1, 0] - truth.b[:, SNIFFER, 0]
    verts = np.stack([np.stack([x, np.full(B, 620.0)], -1), np.stack([x, np.full(B, 700.0)], -1)], axis=1)
    with pytest.raises(AssertionError):
        run_beams(model, truth, SNIFFER, off, verts, np.full(B, model.sniffer_radius_mm))


def _corr(a, b):
    return float(np.corrcoef(a, b)[0, 1])


def test_beam_level_noise_is_as_specified():
    """Over 480,000 switches (40,000 trials, each through the three beams along
    +y and back): every switch's level noise has the stated sigma (edge noise
    and pass jitter in quadrature) and zero mean, consecutive switches of a
    beam and the switches of different beams are uncorrelated, and no beam
    chatters: exactly one break then one make per beam and crossing."""
    n = 40_000
    model = compile_model(scenario())
    truth = draw(model, np.random.default_rng(5), n)
    sigma = level_sigmas(model)[0]
    hh = model.beam_half_hyst_mm
    off = truth.sniffer_offset
    rad = np.full(n, model.sniffer_radius_mm)
    from twin.truth import reported_for_true
    c = true_crossing(truth)  # the true N/P crossing
    a = reported_for_true(truth, SNIFFER, c + [0.0, -35.0], off)
    b = reported_for_true(truth, SNIFFER, c + [0.0, 35.0], off)
    verts = np.stack([a, b, a], axis=1)
    rng = np.random.default_rng(11)
    noise0 = rng.standard_normal((n, 3)) * sigma
    ch = kernel_chord(truth, SNIFFER, off, verts)
    hits = beam_events(truth, SNIFFER, off, ch, rad, np.zeros((n, 3), bool), noise0, hh, sigma, rng)
    assert hits.valid.all(), "every beam breaks and remakes once per crossing"
    assert (hits.s[..., 1] > hits.s[..., 0]).all() and not hits.blocked_end.any()
    # the level each switch happened at, from the exact true path
    r = ch.r0[:, :, None, None] + ch.u[:, :, None, None] * hits.s[..., None]  # (n, 2, 3, 2, 2)
    p = true_xy(truth, SNIFFER, r.reshape(n, -1, 2)).reshape(r.shape) + off[:, None, None, None]
    nrm = np.stack([-np.sin(truth.beam_angle), np.cos(truth.beam_angle)], -1)[:, None, :, None]
    g = np.abs(np.sum(nrm * (p - truth.beam_point[:, None, :, None]), axis=-1))  # (n, 2, 3, 2)
    noise = g - (rad[:, None, None, None] + np.array([-hh, hh]))
    np.testing.assert_allclose(noise[:, 0, :, 0], noise0, atol=1e-7)  # the first break used the pending level
    assert abs(noise.std() / sigma - 1) < 0.02 and abs(noise.mean()) < 0.02 * sigma
    for kind in (0, 1):
        assert abs(noise[..., kind].std() / sigma - 1) < 0.02, kind
    seq = noise.transpose(0, 2, 1, 3).reshape(n, 3, 4)  # per beam: break, make, break, make
    worst = max(abs(_corr(seq[:, j, i], seq[:, j, i + 1])) for j in range(3) for i in range(3))
    worst = max(worst, *(abs(_corr(seq[:, j, i], seq[:, k, i])) for j in range(3) for k in range(j) for i in range(4)))
    assert worst < 0.02, worst


def test_sniffer_level_noise_is_as_specified():
    """The sniffer's twin: 200,000 enter/leave switches across hole 1 and back,
    at random chord offsets; sigma, zero mean, no correlation, no chatter."""
    n = 50_000
    model = compile_model(scenario())
    truth = draw(model, np.random.default_rng(6), n)
    sigma = level_sigmas(model)[1]
    hh = model.sniff_half_hyst_mm
    off = truth.sniffer_offset
    rng = np.random.default_rng(12)
    dy = rng.uniform(-2.0, 2.0, n)[:, None] * [0.0, 1.0]
    from twin.truth import reported_for_true
    c = truth.holes[:, 1]
    a = reported_for_true(truth, SNIFFER, c + dy - [6.0, 0.0], off)
    b = reported_for_true(truth, SNIFFER, c + dy + [6.0, 0.0], off)
    verts = np.stack([a, b, a], axis=1)
    noise0 = rng.standard_normal((n, model.n_holes)) * sigma
    ch = kernel_chord(truth, SNIFFER, off, verts)
    hits = sniff_events(truth, SNIFFER, off, ch, model.hole_r_eff_mm, np.full(n, -1), noise0, np.ones(n, bool),
                        hh, sigma, rng)
    assert hits.valid[:, :, 1].all() and not hits.valid[:, :, [0, 2]].any()
    assert (hits.s[:, :, 1, 1] > hits.s[:, :, 1, 0]).all() and (hits.hole_end == -1).all()
    r = ch.r0[:, :, None] + ch.u[:, :, None] * hits.s[:, :, 1, :, None]  # (n, 2, 2, 2)
    p = true_xy(truth, SNIFFER, r.reshape(n, -1, 2)).reshape(r.shape) + off[:, None, None]
    d = np.linalg.norm(p - c[:, None, None], axis=-1)
    noise = (d - (model.hole_r_eff_mm + np.array([-hh, hh]))).reshape(n, 4)
    assert abs(noise.std() / sigma - 1) < 0.02 and abs(noise.mean()) < 0.02 * sigma
    assert max(abs(_corr(noise[:, i], noise[:, i + 1])) for i in range(3)) < 0.02


# ---- sniffer ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def holes_cell():
    model = compile_model(scenario())
    truth = draw(model, np.random.default_rng(99), B)
    return model, truth


@pytest.mark.parametrize("dy", [0.0, 2.0, -3.0])
def test_sniffer_chord_across_a_hole(holes_cell, dy):
    """Straight chords along x through hole 1 at several heights: enter then leave."""
    model, truth = holes_cell
    off = truth.sniffer_offset
    c = truth.holes[:, 1]
    verts = reported_line(truth, SNIFFER, off, c + [-8.0, dy], c + [8.0, dy])
    hits, worst = run_sniff(model, truth, SNIFFER, off, verts)
    assert hits.valid[:, 0, 1].all()
    assert (hits.hole_end[:, 0] == -1).all()
    print(f"sniffer chord dy={dy}: worst |Newton - bisection| = {worst * 1e6:.2e} nm")


def test_sniffer_across_all_holes_at_an_angle(holes_cell):
    model, truth = holes_cell
    off = truth.sniffer_offset
    c0, c2 = truth.holes[:, 0], truth.holes[:, 2]
    d = c2 - c0
    verts = reported_line(truth, SNIFFER, off, c0 - 0.2 * d + [0, 1.5], c2 + 0.2 * d - [0, 1.0])
    hits, _ = run_sniff(model, truth, SNIFFER, off, verts)
    assert hits.valid.all()


def test_sniffer_chord_ending_inside_and_starting_inside(holes_cell):
    model, truth = holes_cell
    off = truth.sniffer_offset
    c = truth.holes[:, 2]
    verts = reported_line(truth, SNIFFER, off, c + [0.0, -7.0], c + [0.3, 0.4])
    hits, _ = run_sniff(model, truth, SNIFFER, off, verts)
    assert hits.valid[:, 0, 2, 0].all() and not hits.valid[:, 0, 2, 1].any()
    assert (hits.hole_end[:, 0] == 2).all()
    verts = reported_line(truth, SNIFFER, off, c + [0.3, 0.4], c + [5.0, 5.0])
    hits, _ = run_sniff(model, truth, SNIFFER, off, verts, hole0=np.full(B, 2))
    assert hits.valid[:, 0, 2, 1].all() and not hits.valid[:, 0, 2, 0].any()
    assert (hits.hole_end[:, 0] == -1).all()


def test_sniffer_grazing_inside_the_hysteresis_band(holes_cell):
    """A chord whose closest approach is r_eff (between the enter level r_eff - hh
    and the leave level): the spot never reads HOLE."""
    model, truth = holes_cell
    off = truth.sniffer_offset
    c = truth.holes[:, 1]
    R = model.hole_r_eff_mm
    verts = reported_line(truth, SNIFFER, off, c + [-8.0, R], c + [8.0, R])
    hits, _ = run_sniff(model, truth, SNIFFER, off, verts)
    assert not hits.valid.any()


def test_sniffer_out_of_standoff_reads_nothing(holes_cell):
    model, truth = holes_cell
    off = truth.sniffer_offset
    c = truth.holes[:, 1]
    verts = reported_line(truth, SNIFFER, off, c + [-8.0, 0.0], c + [8.0, 0.0])
    hits, _ = run_sniff(model, truth, SNIFFER, off, verts, in_range=np.array([False, True, False]))
    assert hits.valid[1, 0, 1].all() and (hits.hole_end[[0, 2], 0] == -1).all()


def test_sniffer_spiral_polyline(holes_cell):
    """K consecutive short chords of the search spiral, started 6 mm off a hole:
    every enter and leave along the whole spiral, against the reference."""
    model, truth = holes_cell
    off = truth.sniffer_offset
    v = spiral_polyline(2.0, 9.0, 0.5)[:160]
    from twin.truth import reported_for_true
    start = reported_for_true(truth, SNIFFER, truth.holes[:, 1] + [4.0, -4.5], off)
    verts = start[:, None] + v[None]
    hits, _ = run_sniff(model, truth, SNIFFER, off, verts)
    assert hits.valid[..., 0].sum() >= B  # it does find the hole
    # first_entry (the spiral's own search kernel) finds the same first HOLE reading
    ch = kernel_chord(truth, SNIFFER, off, verts)
    found, kk, hh, s_hit, _ = first_entry(truth, SNIFFER, off, ch, model.hole_r_eff_mm,
                                         np.zeros((B, model.n_holes)), model.sniff_half_hyst_mm, 0.0,
                                         np.random.default_rng(0))
    for b in range(B):
        ks, hs = np.nonzero(hits.valid[b, :, :, 0])
        order = np.lexsort((hits.s[b, ks, hs, 0], ks))
        assert found[b]
        assert (kk[b], hh[b]) == (ks[order[0]], hs[order[0]])
        assert abs(s_hit[b] - hits.s[b, ks[order[0]], hs[order[0]], 0]) < NEWTON_TOL


# ---- ties at the start of a segment (zero hysteresis) ------------------------------------
def test_sniffer_stopped_on_the_edge_moving_in_stays_in_the_hole(holes_cell):
    """With zero hysteresis and zero latency a module stops exactly where the spot
    entered the hole (the spiral does this), then brakes further in. Its spot is
    inside the hole all along, so there must be no SURFACE reading at s = 0.
    The closed form tests `C >= r_out^2` at s = 0 without looking at the
    direction of motion, so a rounding-level excess makes a spurious leave."""
    model, truth = holes_cell
    t1 = take(truth, np.array([0]))
    c = t1.holes[0, 1]
    R = model.hole_r_eff_mm
    off = np.zeros((1, 2))
    spurious = 0
    angles = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    for ang in angles:
        u = np.array([np.cos(ang), np.sin(ang)])
        p0 = c + R * u
        p1 = p0 - 0.025 * u  # 25 um further in
        ch = chord(p0[None, None], p1[None, None], off, p0[None, None], p1[None, None])
        h = sniff_events(t1, SNIFFER, off, ch, R, np.array([1]), np.zeros((1, 3)), np.array([True]), 0.0, 0.0,
                         np.random.default_rng(0))
        spurious += int(h.hole_end[0, 0] != 1)
    assert spurious == 0, f"{spurious} of {len(angles)} stops on the edge left the hole at s = 0"


def test_beam_stopped_on_the_make_level_moving_in_stays_broken(cell):
    """The beam kernel's twin of the sniffer tie: blocked, stopped exactly at
    |g| = rad with zero hysteresis, moving further into the beam: no make."""
    model, truth = cell
    t1 = take(truth, np.array([0]))
    th = t1.beam_angle[0, 0]
    n = np.array([-np.sin(th), np.cos(th)])
    q = t1.beam_point[0, 0]
    rad = model.sniffer_radius_mm
    off = np.zeros((1, 2))
    spurious = 0
    offsets = np.linspace(-30.0, 30.0, 50)
    for x in offsets:
        along = np.array([np.cos(th), np.sin(th)])
        p0 = q + x * along - rad * n
        p1 = p0 + 0.025 * n
        ch = chord(p0[None, None], p1[None, None], off, p0[None, None], p1[None, None])
        h = beam_events(t1, SNIFFER, off, ch, np.array([rad]), np.ones((1, 3), bool) & (np.arange(3) == 0),
                        np.zeros((1, 3)), 0.0, 0.0, np.random.default_rng(0))
        spurious += int(not h.blocked_end[0, 0, 0])
    assert spurious == 0, f"{spurious} of {len(offsets)} stops on the make level remade the beam at s = 0"


def test_the_comparators_compiled_and_numpy_forms_agree():
    """twin.comparator's rule is written twice: `entered` and `left` for the compiled
    kernels (beams, round holes), `step` for numpy callers (polygonal holes). On
    random segments, levels starting inside and out, enter and leave points on
    either side of the segment and at its ends, they give the same switches, the
    same pending noise and the same state."""
    from twin.comparator import entered, left, step

    rng = np.random.default_rng(5)
    n = 4000
    inside, ok = rng.random(n) < 0.4, rng.random(n) < 0.9
    pend, f_in, f_out = rng.normal(size=(3, n))
    length = rng.choice([0.0, 1.0, 5.0], n)
    s_in = rng.choice([-1.0, 0.0, 0.5, 1.0, 3.0, 5.0, np.inf], n)
    base = rng.choice([-1.0, 0.0, 0.2, 1.0, 4.0, 6.0, np.inf], n)

    def leave(noise):  # where the leave lands depends on the level noise it is given
        return base + np.where(noise > 0, 1.0, 0.0), noise

    got = step(inside, pend, f_in, f_out, lambda p: (s_in, p), leave, length, ok)
    for i in range(n):
        came = entered(ok[i], inside[i], s_in[i], length[i])
        noise = f_in[i] if came else pend[i]
        s_out = base[i] + (1.0 if noise > 0 else 0.0)
        went, p, now = left(ok[i], inside[i], came, s_in[i], s_out, length[i], f_in[i], f_out[i], pend[i])
        assert (came, went, p, now) == (got[2][i], got[3][i], got[6][i], got[7][i]), i
    assert got[2].any() and got[3].any() and (got[2] & got[3]).any() and (got[3] & ~got[2]).any()


def test_round_distance_is_the_norms_sum():
    """The spot's distance from each hole, compiled, is np.linalg.norm's sum and root
    bit for bit (the reading at rest compares it with a level)."""
    from twin.holeshape import RoundHole
    rng = np.random.default_rng(8)
    p = rng.uniform(-200, 200, (50, 2))
    holes = rng.uniform(-200, 200, (50, 3, 2))
    holes[0, 0] = p[0]  # on the axis: 0.0
    d = p[:, None] - holes
    want = np.sqrt(np.sum(d * d, axis=-1))
    assert RoundHole(1.0).distance(p, holes).tobytes() == want.tobytes()


def test_beam_state_after_a_motion_in_place():
    """A beam's blocking state and pending noise, brought to the motion's end in the
    cell state's own (strided) view: broken if it was or broke, unless it made; the
    noise a made (else broken) switch left, else the pending one."""
    from twin.hits import beam_state_at
    from twin.sensors import BeamHits
    rng = np.random.default_rng(9)
    b = 40
    valid = rng.random((b, 1, 3, 2)) < 0.4
    after = rng.standard_normal((b, 1, 3, 2))
    blocked = rng.random((b, 2, 3)) < 0.5
    noise = rng.standard_normal((b, 2, 3))
    h = BeamHits(np.zeros((b, 1, 3, 2)), valid, valid[..., 0], noise[:, None, 0], after)
    was_b, was_n, other = blocked[:, 0].copy(), noise[:, 0].copy(), (blocked[:, 1].copy(), noise[:, 1].copy())
    v = beam_state_at(h, blocked[:, 0], noise[:, 0], None)
    broke, made = valid[:, 0, :, 0], valid[:, 0, :, 1]
    assert v.tobytes() == valid[:, 0].tobytes()
    np.testing.assert_array_equal(blocked[:, 0], (was_b | broke) & ~made)
    np.testing.assert_array_equal(noise[:, 0], np.where(made, after[:, 0, :, 1],
                                                        np.where(broke, after[:, 0, :, 0], was_n)))
    np.testing.assert_array_equal(blocked[:, 1], other[0])  # the other tool's untouched
    np.testing.assert_array_equal(noise[:, 1], other[1])
