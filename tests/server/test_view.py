"""The 3D view's adapter: a real Cell's events in, viser handles out.

Each test starts a real ViserServer on a free port (port 0) and closes it.
Most run no frame thread (`animate=False`): the test calls `step` with its own
wall clock, so the frames it checks are exactly the ones it asks for; the last
one runs the frame thread as the server does."""

from __future__ import annotations

import time

import numpy as np
import pytest

from server.view.estimates import SIGMA_MAGNIFY
from server.view.live import CellView
from server.view.scene import BROKEN, MADE, M
from server.view.timeline import INSTANT, SimClock, Track, movement_from
from twin.cell import Cell
from twin.model import BEAMS, GRIPPER, MODULES, SNIFFER
from twin.motion import position_at_event
from twin.scenario import Scenario
from twin.truth import true_xy

UM = 1e-3
#: viser skips a pose update within np.allclose (rtol 1e-5) of the last: ~13 um at 1.3 m
POSE_TOL = 15 * UM


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def rig():
    """(cell, view, events, clock): a cell whose every event goes to the view."""
    clock = FakeClock()
    cell = Cell(Scenario(), seed=3)
    view = CellView(cell, port=0, animate=False, clock=clock)
    events: list[dict] = []

    def sink(ev):
        events.append(ev)
        view.handle(ev)

    cell.subscribe(sink)
    yield cell, view, events, clock
    view.close()


def shown(view: CellView, module: str) -> np.ndarray:
    """What the handles say: the module frame's xy and its tool frame's z, in mm."""
    n = view.nodes.modules[module]
    return np.array([n.frame.position[0], n.frame.position[1], n.tool.position[2]]) / M


def colour(view: CellView, beam: str) -> tuple[int, ...]:
    return tuple(int(v) for v in view.nodes.beams[beam].colors)


def true_of(cell: Cell, module: int, r) -> np.ndarray:
    return true_xy(cell.truth, module, np.asarray(r, dtype=float)[None, :2])[0]


def test_server_listens_on_a_free_port(rig):
    _, view, _, _ = rig
    assert view.port > 0 and view.url == f"http://127.0.0.1:{view.port}"


def test_after_a_motion_the_handles_hold_the_true_pose(rig):
    cell, view, events, _ = rig
    cell.jog("gripper", delta_mm=[25.0, 40.0, -30.0])
    view.settle()
    snap = cell.snapshot()["modules"]["gripper"]
    got = shown(view, "gripper")
    # the view draws the true axis for the reported position; the settled
    # repeatability (sigma 2 um) is the only thing it leaves out
    assert got[:2] == pytest.approx([snap["true_mm"]["x"], snap["true_mm"]["y"]], abs=POSE_TOL)
    assert got[2] == pytest.approx(snap["reported_mm"]["z"], abs=1e-9)
    # ... and the belief ghost sits at the reported position
    ghost = view.nodes.modules["gripper"].ghost.position / M
    assert ghost[:2] == pytest.approx([snap["reported_mm"]["x"], snap["reported_mm"]["y"]], abs=POSE_TOL)
    assert [e["type"] for e in events].count("motion") == 2  # xy first, then down


def test_motion_animates_in_sim_time(rig):
    cell, view, events, clock = rig
    view.time_scale = 0.5  # as the server would pace: 0.5 simulated s per wall s
    clock.now = 200.0
    cell.jog("gripper", delta_mm=[0.0, 120.0, 0.0])
    (motion,) = [e for e in events if e["type"] == "motion"]
    t0, dur = motion["t_s"], motion["duration_s"]
    assert dur > 0.3
    for frac in (0.0, 0.25, 0.5, 0.9, 1.0, 1.5):
        wall = 200.0 + (t0 + frac * dur) / 0.5  # the motion arrived at wall 200 with the clock at 0
        t = view.step(wall)
        assert t == pytest.approx(min(t0 + frac * dur, t0 + dur))
        r = position_at_event(motion, t)
        assert shown(view, "gripper")[:2] == pytest.approx(true_of(cell, GRIPPER, r), abs=POSE_TOL)
    # the sniffer did not move
    home = cell.snapshot()["modules"]["sniffer"]["true_mm"]
    assert shown(view, "sniffer")[:2] == pytest.approx([home["x"], home["y"]], abs=10 * UM)


def test_beam_colours_follow_the_switches(rig):
    cell, view, events, _ = rig
    assert {colour(view, b) for b in "MNP"} == {MADE}
    # the sniffer tip approaches beam M from below at pass height, in 1 mm steps, until it breaks
    cell.jog("sniffer", target_mm=[400.0, 580.0, None])
    cell.jog("sniffer", target_mm=[None, None, 28.0])
    broke = None
    for _ in range(120):
        n = len(events)
        cell.jog("sniffer", delta_mm=[0.0, 1.0, 0.0])
        sw = [e for e in events[n:] if e["type"] == "switch"]
        if any(e.get("beam") == "M" and e["state"] == "broken" for e in sw):
            broke = sw
            break
    assert broke is not None, "the sniffer never broke beam M"
    view.settle()
    assert colour(view, "M") == BROKEN
    assert cell.snapshot()["beams"]["M"]["broken"] is True
    assert colour(view, "N") == MADE and colour(view, "P") == MADE
    # on through M: it is made again
    for _ in range(20):
        n = len(events)
        cell.jog("sniffer", delta_mm=[0.0, 1.0, 0.0])
        if any(e.get("beam") == "M" and e["state"] == "made" for e in events[n:]):
            break
    view.settle()
    assert colour(view, "M") == MADE
    assert {b: colour(view, b) == BROKEN for b in "MNP"} == {
        b: v["broken"] for b, v in cell.snapshot()["beams"].items()}


def test_a_hole_localization_draws_edges_fit_and_path(rig):
    cell, view, events, _ = rig
    cell.calibrate()
    cell.localize_sniffer()
    rep = cell.localize_hole(1)
    view.settle()
    hole = view.nodes.holes[1]
    shown = [e for e in hole.edges if e.visible]
    assert hole.fit.visible and len(shown) == len(rep["edges_mm"])
    # the fitted centre's 1-sigma ellipse, x SIGMA_MAGNIFY: its semi-axes are the report's
    assert hole.sigma.visible
    pts = hole.sigma.points[:, 0, :2] / M
    r = np.hypot(*(pts - pts.mean(axis=0)).T) / (SIGMA_MAGNIFY * 1e-3)  # um from its centre, at any angle
    assert [r.max(), r.min()] == pytest.approx([rep["ellipse_um"]["major"], rep["ellipse_um"]["minor"]], rel=0.01)
    true_c = cell.truth.holes[0, 1]
    r_eff = cell.model.hole_r_eff_mm
    assert hole.frame.position[:2] / M == pytest.approx(true_c, rel=1e-5)
    for node in shown:  # each detected edge lies on the true rim, in the hole's own frame
        assert np.hypot(*(node.position[:2] / M)) == pytest.approx(r_eff, abs=0.01)
    centre = hole.fit.points.reshape(-1, 3)[:, :2].mean(axis=0) / M  # the fitted centre, local
    # drawn where the estimate puts it: off the true axis by the estimate's error (um)
    assert np.hypot(*centre) * 1e3 == pytest.approx(rep["error_um"]["radial"], abs=0.5)
    # the sniffer's path: the Fig. 6 crossings (the rough guess lands in the hole: no spiral), near the hole
    trail = view.trails["sniffer"]
    assert trail.n > 0 or len(trail.corners) > 2
    pts = np.concatenate([h.points.reshape(-1, 3) for h in trail.frozen] + [trail.live.points.reshape(-1, 3)])
    near = np.hypot(*(pts[:, :2] / M - true_c).T) < 20.0
    assert near.sum() >= 8


def test_an_insertion_fills_the_hole_and_updates_the_inset(rig):
    cell, view, events, _ = rig
    cell.calibrate()
    rep = cell.insert(2)
    view.settle()
    assert rep["outcome"]["inserted"]
    peg = view.nodes.holes[2].peg
    assert peg.visible
    ins = next(e for e in events if e["type"] == "insertion")
    assert peg.position[:2] / M == pytest.approx(np.asarray(ins["miss_um"]) * UM, abs=1e-6)  # local to the hole
    assert not view.nodes.modules["gripper"].peg.visible  # released
    assert "inserted" in view.gui.target.content and "hole 2" in view.gui.target.content


def test_estop_stop_cuts_the_motion_where_it_stopped(rig):
    cell, view, _, clock = rig
    view.time_scale = 1.0
    r0 = cell.snapshot()["modules"]["sniffer"]["reported_mm"]
    motion = {"type": "motion", "t_s": 1.0, "module": "sniffer", "from_mm": [r0["x"], r0["y"], r0["z"]],
              "to_mm": [r0["x"] - 200.0, r0["y"], r0["z"]], "planned_to_mm": [r0["x"] - 200.0, r0["y"], r0["z"]],
              "duration_s": 1.0 + 200.0 / 300.0, "v0_mm_s": 0.0, "v1_mm_s": 0.0, "vmax_mm_s": 300.0,
              "accel_mm_s2": 2000.0, "category": "jog"}
    view.handle(motion)
    view.step(clock.now + 1.2)  # 0.2 s into the motion
    at = position_at_event(motion, 1.5)
    view.handle({"type": "estop_stop", "t_s": 1.5, "module": "sniffer", "at_mm": list(at)})
    view.settle()
    view.step(clock.now + 10.0)  # however long we wait, it stays where it stopped
    assert shown(view, "sniffer")[:2] == pytest.approx(true_of(cell, SNIFFER, at), abs=POSE_TOL)


def test_a_reset_rebuilds_the_scene(rig):
    """(Each viewer's toggles are its own and survive a rebuild: test_view_clients.py.)"""
    cell, view, _, _ = rig
    assert not view.nodes.belief.visible and view.nodes.trail.visible  # the shared defaults
    cell.jog("gripper", delta_mm=[50.0, 0.0, 0.0])
    new = Cell(Scenario(), seed=11)
    view.set_cell(new)  # what the server does after a reset
    home = new.snapshot()["modules"]["gripper"]["true_mm"]
    assert shown(view, "gripper")[:2] == pytest.approx([home["x"], home["y"]], abs=10 * UM)
    assert view.nodes.beams["M"].points[0, 0, 1] / M == pytest.approx(
        new.truth.beam_point[0, 0, 1] + np.tan(new.truth.beam_angle[0, 0]) * (view.nodes.beams["M"].points[0, 0, 0] / M
                                                                             - new.truth.beam_point[0, 0, 0]),
        abs=1e-3)


# ---- the clock alone ------------------------------------------------------------------------
def test_clock_estimates_the_pace_from_arrivals():
    c = SimClock()
    c.reset(0.0)
    # a 2 s motion paced at 0.5: the next event arrives 4 s of wall later
    c.arrive(0.0, floor=0.0, horizon=2.0)
    c.arrive(4.0, floor=2.0, horizon=3.0)
    assert c.pace == pytest.approx(0.5)
    assert c.now(5.0) == pytest.approx(2.5)
    assert c.now(60.0) == pytest.approx(3.0)  # never past what the events describe
    # idle time between commands lowers no estimate
    c.arrive(100.0, floor=3.0, horizon=4.0)
    assert c.pace == pytest.approx(0.5)


def test_clock_shows_end_states_for_a_burst():
    c = SimClock()
    c.reset(0.0)
    for k in range(5):
        c.arrive(1e-5 * k, floor=float(k), horizon=float(k + 1))
    assert c.pace == INSTANT and c.now(1e-4) == pytest.approx(5.0)


def test_track_positions_follow_the_profile():
    ev = {"type": "motion", "t_s": 2.0, "module": "gripper", "from_mm": [0.0, 0.0, 80.0], "to_mm": [100.0, 0.0, 80.0],
          "planned_to_mm": [100.0, 0.0, 80.0], "duration_s": 0.0, "v0_mm_s": 0.0, "v1_mm_s": 0.0,
          "vmax_mm_s": 300.0, "accel_mm_s2": 2000.0}
    ev["duration_s"] = 100.0 / 300.0 + 300.0 / 2000.0
    tr = Track(np.array([0.0, 0.0, 80.0]))
    tr.add(movement_from(ev, tr.last_position()))
    assert tr.at(1.0) == pytest.approx([0, 0, 80])
    assert tr.at(2.0 + ev["duration_s"] / 2) == pytest.approx([50, 0, 80], abs=1e-9)
    assert tr.at(99.0) == pytest.approx([100, 0, 80])
    tr.stop(2.1, None)
    assert tr.at(99.0)[0] == pytest.approx(0.5 * 2000.0 * 0.1**2)


def test_the_frame_thread_draws_on_its_own():
    cell = Cell(Scenario(), seed=4)
    view = CellView(cell, port=0, time_scale="instant", fps=60)
    try:
        cell.subscribe(view.handle)
        cell.jog("sniffer", delta_mm=[-30.0, 0.0, 0.0])
        want = cell.snapshot()["modules"]["sniffer"]["true_mm"]
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            if np.allclose(shown(view, "sniffer")[:2], [want["x"], want["y"]], atol=POSE_TOL):
                break
            time.sleep(0.02)
        assert shown(view, "sniffer")[:2] == pytest.approx([want["x"], want["y"]], abs=POSE_TOL)
        assert view.frames > 1
    finally:
        view.close()
    assert view._thread is None


def test_every_camera_preset_matches_the_jog_pads():
    """Each preset looks along +y from the -y side: +x runs right on screen and +y away
    (up), as on the console's pads; and each group's labels show with its preset."""
    from server.view.gui import camera_presets

    cell = Cell(Scenario(), seed=3)
    for name, (pos, look) in camera_presets(cell.model, cell.truth).items():
        assert pos[0] == pytest.approx(look[0]), name  # no sideways turn: x stays the screen's x
        assert pos[1] < look[1] and pos[2] > look[2], name


def test_labels_follow_the_camera_preset():
    from server.view.scene import show_labels

    view = CellView(Cell(Scenario(), seed=3), port=0, animate=False)
    try:
        view.step()
        groups = view.nodes.labels
        # the overview: each module, the cross-beam and the fixture; the cross-beam: each beam and C; the
        # fixture: each hole
        assert len(groups["Overview"]) == len(MODULES) + 2 and len(groups["Cross-beam"]) == len(BEAMS) + 1
        assert len(groups["Fixture"]) == view.model.n_holes
        assert all(h.visible for h in groups["Overview"]) and not any(h.visible for h in groups["Fixture"])
        show_labels(view.nodes, "Fixture")
        assert all(h.visible for h in groups["Fixture"]) and not any(h.visible for h in groups["Overview"])
    finally:
        view.close()


def test_a_square_peg_cell_is_drawn_true_to_shape():
    """A prism cell: the held peg, the tray's and the holes are prisms (meshes), each
    hole's frame turned with its plate; the held peg turns with the fingers; a hole's
    fitted walls and edge points lie on its true walls in its own frame; an inserted
    peg is drawn in its hole at its miss."""
    import viser

    from twin.polygon import edge_normals, edge_offsets, rotate
    from twin.scenario import apply_overrides, validate
    sc = validate(apply_overrides(Scenario().model_dump(exclude={"rows"}), {"peg.shape": "polygon"}))
    cell = Cell(sc, seed=4)
    view = CellView(cell, port=0, animate=False, clock=FakeClock())
    try:
        cell.subscribe(view.handle)
        n = view.nodes
        assert isinstance(n.modules["gripper"].peg, viser.MeshHandle) and isinstance(n.tray_peg, viser.MeshHandle)
        turn = float(cell.truth.plate_rot[0])
        for hole in n.holes:
            assert hole.frame.wxyz == pytest.approx([np.cos(turn / 2), 0, 0, np.sin(turn / 2)])
        cell.calibrate()
        cell.localize_sniffer()
        rep = cell.localize_hole(1)
        view.settle()
        hole = n.holes[1]
        walls, offs = edge_normals(cell.model.sniff_poly_mm), edge_offsets(cell.model.sniff_poly_mm)
        for node in (e for e in hole.edges if e.visible):  # each edge point on a true wall (its level set)
            p = node.position[:2] / M
            assert np.min(np.abs(walls @ p - offs)) < 0.01
        fitted = hole.fit.points[:, 0, :2] / M  # the fitted walls' corners, local: near the true ones
        true_corners = rotate(cell.model.sniff_poly_mm, rep["angle"]["error_mrad"] * 1e-3)
        assert np.abs(fitted - true_corners).max() < 0.05
        cell.localize_peg()  # picked and passed: the held prism drawn at its true angle
        view.settle()
        from twin.state import part_angle
        a = float(part_angle(cell.truth, cell.state)[0])
        # (the event carries the angle to 1e-6 deg)
        assert n.modules["gripper"].peg.wxyz == pytest.approx([np.cos(a / 2), 0, 0, np.sin(a / 2)], abs=1e-7)
        cell.put_back()
        out = cell.insert(2)
        view.settle()
        assert out["outcome"]["inserted"] and n.holes[2].peg.visible
        # the inset's target is the square of misses that insert square to the hole (+- c/2), not a circle
        svg = view.gui.target.content
        assert "<polygon" in svg and "<circle cx=\"120\" cy=\"120\" r=" not in svg.split("<polygon")[0]
        assert np.hypot(*(n.holes[2].peg.position[:2] / M)) * 1e3 == pytest.approx(
            out["outcome"]["radial_error_um"], abs=0.01)
    finally:
        view.close()
