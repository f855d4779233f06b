"""The spiral search for a hole, the strategy's side (twin.search): the
Archimedean polyline it follows and `search_hole`'s decisions (found, not
found, refused). Units: mm."""

from __future__ import annotations

import numpy as np
import pytest

from twin.errors import InterlockError, StrategyError
from twin.executor import Executor
from twin.model import SNIFFER, compile_model
from twin.scenario import Scenario, apply_overrides, validate
from twin.search import search_hole, spiral_vertices
from twin.state import initial_state
from twin.truth import draw, reported_for_true

NOISELESS = {
    "crossbeam.edge_noise_um": 0.0, "sniffer.edge_noise_um": 0.0, "modules.repeatability_um": 0.0,
    "modules.pass_jitter_um": 0.0, "crossbeam.latency_min_us": 0.0, "crossbeam.latency_max_us": 0.0,
    "crossbeam.hysteresis_um": 0.0, "sniffer.hysteresis_um": 0.0,
}
SPIRALS = [(2.0, 15.0, 0.5), (1.0, 6.0, 0.2), (3.0, 20.0, 1.0)]  # pitch, r_max, step


# ---- the polyline -----------------------------------------------------------------------------------
@pytest.mark.parametrize("pitch,r_max,step", SPIRALS)
def test_vertices_lie_on_an_archimedean_spiral(pitch, r_max, step):
    """r = pitch theta / 2 pi from the centre, theta the unwrapped polar angle."""
    v = spiral_vertices(pitch, r_max, step)
    np.testing.assert_array_equal(v[0], [0.0, 0.0])
    theta = np.unwrap(np.arctan2(v[1:, 1], v[1:, 0]))
    assert theta[0] > 0 and (np.diff(theta) > 0).all()  # counter-clockwise, never turning back
    np.testing.assert_allclose(np.linalg.norm(v[1:], axis=1), pitch * theta / (2 * np.pi), rtol=0, atol=1e-9)


@pytest.mark.parametrize("pitch,r_max,step", SPIRALS)
def test_radius_grows_by_the_pitch_per_turn(pitch, r_max, step):
    """Where the polyline crosses the +x axis, turn after turn: pitch apart."""
    v = spiral_vertices(pitch, r_max, step)
    a, b = v[:-1], v[1:]
    up = (a[:, 1] < 0) & (b[:, 1] >= 0) & (a[:, 0] > 0)
    f = -a[up, 1] / (b[up, 1] - a[up, 1])
    x = a[up, 0] + f * (b[up, 0] - a[up, 0])
    assert x.size >= r_max / pitch - 2
    np.testing.assert_allclose(np.diff(x), pitch, rtol=0.02)


@pytest.mark.parametrize("pitch,r_max,step", SPIRALS)
def test_vertices_are_about_a_step_apart_out_to_r_max(pitch, r_max, step):
    v = spiral_vertices(pitch, r_max, step)
    d = np.linalg.norm(np.diff(v, axis=0), axis=1)
    assert abs(np.median(d) / step - 1) < 0.01
    assert 0.95 * step < d.min() and d.max() < 1.3 * step  # the first chords, near the centre, are longest
    r = np.linalg.norm(v, axis=1)
    assert r[-1] == r.max() and r_max - step < r[-1] <= r_max


@pytest.mark.parametrize("pitch,r_max,step", SPIRALS)
def test_the_spiral_passes_within_half_a_pitch_of_every_point_in_reach(pitch, r_max, step):
    """Why the pitch must be below the smallest hole diameter: any hole centred
    within r_max - pitch of the start has the polyline pass within half a pitch
    (plus a chord's sag) of its centre, so its spot enters the hole."""
    v = spiral_vertices(pitch, r_max, step)
    rng = np.random.default_rng(0)
    rho, ang = (r_max - pitch) * np.sqrt(rng.uniform(0, 1, 2000)), rng.uniform(0, 2 * np.pi, 2000)
    q = np.stack([rho * np.cos(ang), rho * np.sin(ang)], -1)
    a, d = v[:-1], np.diff(v, axis=0)
    t = np.clip(np.einsum("qnk,nk->qn", q[:, None] - a[None], d) / np.sum(d * d, axis=-1), 0, 1)
    dist = np.linalg.norm(q[:, None] - (a[None] + t[..., None] * d[None]), axis=-1).min(axis=1)
    assert dist.max() < pitch / 2 + 0.05 * step


# ---- search_hole -----------------------------------------------------------------------------------
def start(n: int, per_trial: bool = False, seed: int = 3, noiseless: bool = True, **over):
    over = {**NOISELESS, **over} if noiseless else over
    model = compile_model(validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), over)))
    rng = np.random.default_rng(seed)
    truth = draw(model, rng, n)
    st = initial_state(model, truth, rng)
    return model, truth, st, Executor(model, truth, st, rng, per_trial=per_trial)


def at_standoff(ex, truth, true_target) -> np.ndarray:
    """The sniffer's tip truly over true_target (B, 2), at its standoff: the reported xy."""
    r = reported_for_true(truth, SNIFFER, true_target, truth.sniffer_offset)
    ex.move(SNIFFER, xy=r)
    ex.move(SNIFFER, z=ex.sc.fixture.plate_top_mm + ex.sc.sniffer.standoff_mm)
    return r


@pytest.mark.parametrize("noise", ["noiseless", "defaults"])
def test_finds_a_hole_a_few_mm_from_the_guess(noise):
    model, truth, st, ex = start(8, noiseless=noise == "noiseless")
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    away = np.stack([np.cos(ang), np.sin(ang)], -1) * np.linspace(3.5, 9.0, 8)[:, None]
    centre = at_standoff(ex, truth, truth.holes[:, 1] + away)
    assert (st.sniff == -1).all()
    found = search_hole(ex, SNIFFER, centre, "sniffing")
    assert found.all() and (st.sniff == 1).all()
    assert (ex.spent["sniffing"] > 0).all()


def test_a_guess_inside_the_hole_does_not_move():
    model, truth, st, ex = start(3)
    centre = at_standoff(ex, truth, truth.holes[:, 1] + [1.0, -1.0])
    before = st.copy()
    assert search_hole(ex, SNIFFER, centre, "sniffing").all()
    np.testing.assert_array_equal(st.r, before.r)
    np.testing.assert_array_equal(st.clock, before.clock)
    assert "sniffing" not in ex.spent or not ex.spent["sniffing"].any()


def test_a_batch_of_one_that_finds_nothing_raises():
    model, truth, st, ex = start(1, **{"fixture.displacement_mm": 0.0})
    centre = at_standoff(ex, truth, truth.holes[:, 1] + [0.0, -25.0])  # 25 mm off: beyond the 15 mm spiral
    with pytest.raises(StrategyError, match=r"found no hole within 15\.0 mm of the guess"):
        search_hole(ex, SNIFFER, centre, "sniffing")


def test_a_campaign_batch_that_finds_nothing_in_some_trials_goes_on():
    """No error for a batch: the trial out of reach reports not found and ends at
    the spiral's last vertex; the others find their hole."""
    model, truth, st, ex = start(3, **{"fixture.displacement_mm": 0.0})
    centre = at_standoff(ex, truth, truth.holes[:, 1] + np.array([[0.0, -25.0], [4.0, 0.0], [0.0, -5.0]]))
    found = search_hole(ex, SNIFFER, centre, "sniffing")
    assert list(found) == [False, True, True] and list(st.sniff) == [-1, 1, 1]
    sg = ex.sc.strategy
    last = spiral_vertices(sg.spiral_pitch_mm, sg.spiral_max_radius_mm, sg.spiral_step_mm)[-1]
    np.testing.assert_allclose(st.r[0, SNIFFER, :2], centre[0] + last, atol=1e-12)


def test_a_search_box_off_the_platen_is_refused_before_anything_moves():
    _, truth, st, ex = start(1)
    centre = at_standoff(ex, truth, np.array([[735.0, 1050.0]]))  # 15 mm spiral: the footprint leaves the platen
    before = st.copy()
    with pytest.raises(InterlockError, match="off the"):
        search_hole(ex, SNIFFER, centre, "sniffing")
    np.testing.assert_array_equal(st.r, before.r)
    _, truth, st, ex = start(2, per_trial=True)
    centre = at_standoff(ex, truth, np.stack([truth.holes[0, 1] + [4.0, 0.0], [735.0, 1050.0]]))
    before = st.copy()
    found = search_hole(ex, SNIFFER, centre, "sniffing")
    assert list(found) == [True, False] and list(st.refused) == ["", "off the platen"]
    np.testing.assert_array_equal(st.r[1], before.r[1])


def test_a_guess_inside_the_hole_costs_no_time_while_other_trials_search():
    model, truth, st, ex = start(2)
    centre = at_standoff(ex, truth, truth.holes[:, 1] + np.array([[1.0, -1.0], [4.0, 0.0]]))
    t0 = st.clock[:, SNIFFER].copy()
    assert search_hole(ex, SNIFFER, centre, "sniffing").all()
    assert st.clock[1, SNIFFER] > t0[1]  # the other trial searched
    assert st.clock[0, SNIFFER] == t0[0]  # as in test_a_guess_inside_the_hole_does_not_move
