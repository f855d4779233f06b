"""Prismatic parts against the beams (twin.prism, twin.polygon; twin-physics
section 8): a held square or keyed peg, at its grasp's offset and turn, passing
the beams along bent true paths. The kernel's switches are checked against the
same dense, slow reference as the cylinder's (tests/twin/test_sensors.py),
whose distance here is the part's own: |g| minus its support towards the line
from the side its axis is on. Units: mm."""

from __future__ import annotations

import numpy as np
import pytest

from tests.twin.test_sensors import B, compare, kernel_chord, kernel_list, ref_switches, reported_line, take
from twin.model import GRIPPER, compile_model
from twin.polygon import rotate, support
from twin.prism import beam_reach
from twin.scenario import Scenario, apply_overrides, validate
from twin.sensors import beam_events
from twin.state import HELD_PEG, TOOL_HELD, initial_state, part_angle
from twin.truth import draw

KEYED = [[-3.175, -3.175], [3.175, -3.175], [3.175, 1.6], [1.9, 3.175], [-1.9, 3.175], [-3.175, 1.6]]
R0 = 5.0  # the reference distance's zero: any constant (levels are R0 -+ half the hysteresis)


def prism_cell(n, seed, vertices=None, **over):
    """(model, truth, state, rng) of n drawn cells whose peg is a prism (default a square)."""
    over = {"peg.shape": "polygon", **over}
    if vertices is not None:
        over["peg.vertices_mm"] = vertices
    model = compile_model(validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), over)))
    rng = np.random.default_rng(seed)
    truth = draw(model, rng, n)
    return model, truth, initial_state(model, truth, rng), rng


def held_prism(vertices=None, seed=5, chamfer=0.0):
    model, truth, st, rng = prism_cell(B, seed, vertices, **{"peg.chamfer_mm": chamfer})
    st.held[:] = HELD_PEG
    st.grasp = rng.uniform(-0.2, 0.2, (B, 2))
    st.grasp_rot = rng.uniform(-0.09, 0.09, B)
    st.theta[:, 1] = np.array([0.0, 0.4, -1.1])  # turned by the theta axis too
    return model, truth, st


def prism_dist(truth1, st1, model, j):
    """The reference's distance of true tool positions to beam j for the held prism."""
    th = truth1.beam_angle[0, j]
    n = np.array([-np.sin(th), np.cos(th)])
    q = truth1.beam_point[0, j]
    v = rotate(model.peg_poly_mm, part_angle(truth1, st1))[0]
    reach_minus, reach_plus = float(support(v, -n)), float(support(v, n))

    def dist(p):
        g = (p - q) @ n
        return np.abs(g) - np.where(g > 0, reach_minus, reach_plus) + R0
    return dist


@pytest.mark.parametrize("vertices", [None, KEYED], ids=["square", "keyed"])
@pytest.mark.parametrize("phi_deg", [90.0, 70.0, 115.0, -120.0])
def test_prism_pass_switches_where_its_vertices_cross(vertices, phi_deg):
    """A pass through the N/P crossing at an angle: six switches, each where the
    part's first (break) or last (make) vertex crosses the line, to < 0.001 um."""
    model, truth, st = held_prism(vertices)
    h = np.full(B, 2.0)  # 2 mm above the tip
    rad = beam_reach(model, truth, st, TOOL_HELD, h)
    c = truth.beam_point[:, 1]
    u = np.array([np.cos(np.radians(phi_deg)), np.sin(np.radians(phi_deg))])
    verts = reported_line(truth, GRIPPER, st.grasp, c - 40 * u, c + 40 * u)
    ch = kernel_chord(truth, GRIPPER, st.grasp, verts)
    hh = model.beam_half_hyst_mm
    hits = beam_events(truth, GRIPPER, st.grasp, ch, rad, np.zeros((B, 3), bool), np.zeros((B, 3)), hh, 0.0,
                       np.random.default_rng(0))
    assert hits.valid.all()
    for b in range(B):
        t1, rows = take(truth, np.array([b])), np.array([b])
        st1 = st.copy()
        st1.theta, st1.grasp_rot = st.theta[rows], st.grasp_rot[rows]
        ref = ref_switches(t1, GRIPPER, st.grasp[b], verts[b], [prism_dist(t1, st1, model, j) for j in range(3)],
                           [False] * 3, R0 - hh, R0 + hh)
        for j in range(3):
            compare(kernel_list(hits.s[b, :, j], hits.valid[b, :, j]), ref[j])


def test_a_square_reaches_farther_across_its_corners():
    """The reach towards a line is the support: half the side square to the beam,
    half the diagonal at 45 deg; a 0.5 mm chamfer 0.2 mm above the tip moves every
    edge in by 0.3 mm (corners along their miters: 0.3 sqrt 2 across a corner)."""
    model, truth, st = held_prism(chamfer=0.5)
    beam_turn = truth.beam_angle[:, 0]  # beam M: turn the square to it, then 45 deg more
    st.theta[:, 1] = -truth.phi - st.grasp_rot + beam_turn + np.array([0.0, np.pi / 4, 0.0])
    full = beam_reach(model, truth, st, TOOL_HELD, np.full(B, 3.0))
    np.testing.assert_allclose(full[0, 0], [3.175, 3.175], atol=1e-12)
    np.testing.assert_allclose(full[1, 0], [3.175 * np.sqrt(2)] * 2, atol=1e-12)
    tip = beam_reach(model, truth, st, TOOL_HELD, np.full(B, 0.2))
    np.testing.assert_allclose(tip[0, 0], [3.175 - 0.3] * 2, atol=1e-12)
    np.testing.assert_allclose(tip[1, 0], [(3.175 - 0.3) * np.sqrt(2)] * 2, atol=1e-12)
    assert (beam_reach(model, truth, st, TOOL_HELD, np.full(B, -0.1)) == 0).all()  # below its tip: nothing


# ---- the part and its cell ------------------------------------------------------------------------
@pytest.mark.parametrize(("vertices", "says"), [
    ([[1, 1], [-1, 1], [-1, -1], [1, -1]][::-1], "clockwise"),
    ([[-1, -1], [1, -1], [0, -0.5], [1, 1], [-1, 1]], "concave at vertex 2"),
    ([[-1, -1], [1, -1], [1, -1], [-1, 1]], "coincide"),
    ([[-1, -1], [0, -1], [1, -1], [1, 1], [-1, 1]], "straight"),
    ([[1, 1], [3, 1], [3, 3], [1, 3]], "axis"),
    ([[-1, -1], [1, -1]], "at least 3"),
])
def test_a_bad_polygon_is_named(vertices, says):
    from twin.errors import ScenarioError
    with pytest.raises(ScenarioError, match=says):
        validate(apply_overrides(Scenario().model_dump(exclude={"rows"}),
                                 {"peg.shape": "polygon", "peg.vertices_mm": vertices}))
    with pytest.raises(ScenarioError, match="vertices_mm is for peg.shape = 'polygon'"):
        validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), {"peg.vertices_mm": KEYED}))


def test_symmetry_and_the_least_turn():
    from twin.polygon import square, symmetry_order, wrap_symmetric
    assert symmetry_order(square(6.35)) == 4 and symmetry_order(np.array(KEYED)) == 1
    hexagon = 3.0 * np.stack([np.cos(np.arange(6) * np.pi / 3), np.sin(np.arange(6) * np.pi / 3)], axis=-1)
    assert symmetry_order(hexagon) == 6
    np.testing.assert_allclose(wrap_symmetric(np.radians([50.0, -50.0, 44.0, 100.0]), 4),
                               np.radians([-40.0, 40.0, 44.0, 10.0]))


def test_a_prism_cell_turns_its_plate_and_a_round_one_does_not():
    """The plate's holes turn rigidly about their centre (by up to 1 deg for prisms);
    a round part's cell draws no rotation, so its random stream is what it was."""
    model, truth, _ = held_prism()
    assert np.all(np.abs(truth.plate_rot) <= np.radians(1.0)) and np.any(truth.plate_rot != 0)
    d = truth.holes[:, 2] - truth.holes[:, 0]
    np.testing.assert_allclose(np.arctan2(d[:, 1], d[:, 0]), truth.plate_rot, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 60.0, atol=1e-12)
    round_model = compile_model(Scenario())
    assert round_model.plate_rotation_rad == 0 and not round_model.polygon
    t_round = draw(round_model, np.random.default_rng(5), B)
    assert (t_round.plate_rot == 0).all()


# ---- the sniffer over a polygonal hole --------------------------------------------------------------
def wall_distance(truth1, model, h):
    """The reference's signed distance of the spot from hole h's walls (negative
    inside), from the turned vertices edge by edge (not twin.polygon's normals)."""
    v = rotate(model.sniff_poly_mm, truth1.plate_rot)[0] + truth1.holes[0, h]
    edges = [(v[i], v[(i + 1) % len(v)]) for i in range(len(v))]

    def dist(p):
        out = []
        for a, b in edges:
            t = (b - a) / np.linalg.norm(b - a)
            out.append((p - a) @ np.array([t[1], -t[0]]))  # outward for counter-clockwise
        return np.max(out, axis=0)
    return dist


@pytest.mark.parametrize("vertices", [None, KEYED], ids=["square", "keyed"])
@pytest.mark.parametrize(("phi_deg", "dy"), [(0.0, 0.0), (0.0, 2.5), (90.0, -1.0), (33.0, 0.5), (-120.0, 1.5)])
def test_the_spot_flips_on_a_polygonal_hole_s_walls(vertices, phi_deg, dy):
    """Chords across hole 1 of a turned plate at several angles and heights: enter
    then leave, where the spot crosses a wall's level, to < 0.001 um."""
    from tests.twin.test_sensors import run_sniff_shape
    model, truth, _ = held_prism(vertices)
    from twin.model import SNIFFER
    off = truth.sniffer_offset
    u = np.array([np.cos(np.radians(phi_deg)), np.sin(np.radians(phi_deg))])
    c = truth.holes[:, 1] + dy * np.array([-u[1], u[0]])
    verts = reported_line(truth, SNIFFER, off, c - 8.0 * u, c + 8.0 * u)
    hits = run_sniff_shape(model, truth, SNIFFER, off, verts,
                           lambda t1, h: wall_distance(t1, model, h), r_eff=0.0)
    assert hits.valid[:, 0, 1].all() and (hits.hole_end[:, 0] == -1).all()


# ---- the outcome --------------------------------------------------------------------------------
def test_a_square_goes_in_only_square_to_its_hole():
    """25 um clearance: centred and square it goes in; 12 um off along a wall's normal
    it still does (12.5 um room), 13 um it does not; turned 4 mrad about the centre its
    corners reach 3.175 * 4e-3 * sqrt 2 ... beyond 12.5 um: it does not; turned a
    quarter turn (the square's symmetry) it does."""
    from twin.executor import Executor
    from twin.outcome import insertion_outcome
    model, truth, st = held_prism()
    ex = Executor(model, truth, st, np.random.default_rng(0))
    hole = np.ones(B, dtype=int)
    rot = truth.plate_rot
    wall = np.stack([np.cos(rot), np.sin(rot)], axis=-1)  # the hole's +x wall normal

    def place(offset_mm, turn_rad):
        st.grasp_rot[:] = 0.0
        st.theta[:, 1] = rot - truth.phi + turn_rad
        st.eps[:] = 0.0
        axis = truth.holes[np.arange(B), hole] + offset_mm
        from twin.truth import reported_for_true
        st.r[:, GRIPPER, :2] = reported_for_true(truth, GRIPPER, axis, st.grasp)
        return insertion_outcome(ex, hole)

    assert place(0.0, 0.0)["inserted"].all()
    assert place(0.012 * wall, 0.0)["inserted"].all()
    assert not place(0.013 * wall, 0.0)["inserted"].any()
    out = place(0.0, 4e-3)
    assert not out["inserted"].any()
    np.testing.assert_allclose(out["angle_error"], 4e-3, atol=1e-12)
    np.testing.assert_allclose(out["overlap"], 3.175 * (np.cos(4e-3) + np.sin(4e-3)) - 3.1875, atol=1e-9)
    out = place(0.0, np.pi / 2)
    assert out["inserted"].all() and np.abs(out["angle_error"]).max() < 1e-12
