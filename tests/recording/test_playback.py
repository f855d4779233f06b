"""Playback of a recording: the state at the playhead, the viewer's handles at given
playhead times, the controls, and the API (the live cell is never touched)."""

from __future__ import annotations

import numpy as np
import pytest

from server.errors import NoPlayback
from server.sessions.format import SessionStore, read
from server.sessions.playback import Playback
from server.sessions.playback_view import PlaybackScene
from server.sessions.playstate import Timeline
from server.view.scene import BROKEN, MADE
from twin.model import MODULES
from twin.motion import position_at_event
from twin.truth import true_xy

from .conftest import assert_problem

UM = 1e-3
POSE_TOL = 15 * UM  # viser skips pose updates within rtol 1e-5 of the last (~13 um at 1.3 m)


@pytest.fixture
def insert_tl(golden) -> Timeline:
    return Timeline(read(golden("insert")))


def long_motion(tl: Timeline, module: str) -> dict:
    return max((e for e in tl.events if e["type"] == "motion" and e["module"] == module),
               key=lambda e: e["duration_s"])


def beam_break(tl: Timeline) -> tuple[str, float, float]:
    """(beam, broken at, made again at) of the first full break in the recording."""
    for i, e in enumerate(tl.events):
        if e["type"] == "switch" and e["sensor"] == "beam" and e["state"] == "broken":
            for f in tl.events[i + 1:]:
                if f["type"] == "switch" and f.get("beam") == e["beam"] and f["tool"] == e["tool"]:
                    if f["t_s"] - e["t_s"] > 0.02:
                        return e["beam"], e["t_s"], f["t_s"]
                    break
    raise AssertionError("no beam break in the recording")


def test_state_at_the_playhead_is_derived_from_the_recorded_events(insert_tl):
    tl = insert_tl
    mv = long_motion(tl, "gripper")
    t = mv["t_s"] + mv["duration_s"] / 2
    st = tl.state_at(t)
    assert st["modules"]["gripper"]["reported_mm"] == pytest.approx(list(position_at_event(mv, t)), abs=1e-6)
    assert st["modules"]["gripper"]["moving"]
    beam, t_b, t_m = beam_break(tl)
    assert tl.state_at((t_b + t_m) / 2)["beams"][beam] and not tl.state_at(t_m + 1e-6)["beams"][beam]
    result = next(e for e in tl.events if e["type"] == "insertion_result")
    before, after = tl.state_at(result["t_s"] - 1e-3), tl.state_at(result["t_s"])
    assert before["insertions"] == [] and after["insertions"][0]["hole"] == 0
    assert after["insertions"][0]["inserted"] == result["outcome"]["inserted"]
    assert "hole 0" in after["estimates"] and "calibration" in after["estimates"]
    assert tl.state_at(0)["estimates"] == {} and tl.state_at(0)["holding"] == "none"
    pick = next(e for e in tl.events if e["type"] == "pick")
    assert tl.state_at(pick["t_s"])["holding"] == "peg"
    assert st["log"] and all(e["t_s"] <= t + 1e-9 for e in st["log"])
    assert tl.next_time(t) > t and tl.prev_time(t) < t


def test_the_viewer_shows_the_recording_at_given_playhead_times(insert_tl):
    tl = insert_tl
    scene = PlaybackScene(tl, port=0)
    try:
        scene.rebuild()
        mv = long_motion(tl, "gripper")
        beam, t_b, t_m = beam_break(tl)
        checks = [mv["t_s"] + 0.3 * mv["duration_s"], (t_b + t_m) / 2, t_m + 1e-4, tl.duration_s]
        for t in checks + checks[::-1]:  # forward, then back in time (a rebuild) and forward again
            scene.show(t, jump=True)
            for m in MODULES:
                r = tl.tracks[m].at(t)
                p = true_xy(tl.cell.truth, MODULES.index(m), r[None, None, :2])[0, 0]
                shown = scene.module_position_mm(m)
                assert shown[:2] == pytest.approx(p, abs=POSE_TOL) and shown[2] == pytest.approx(r[2], abs=1e-3)
            colours = scene.beam_colors()
            expect = BROKEN if tl.state_at(t)["beams"][beam] else MADE
            assert colours[beam] == expect, (t, beam)
        scene.show((t_b + t_m) / 2, jump=True)
        assert scene.beam_colors()[beam] == BROKEN
        pick = next(e for e in tl.events if e["type"] == "pick")
        scene.show(pick["t_s"] + 0.5, jump=True)
        assert scene.view.nodes.modules["gripper"].peg.visible  # the peg in the gripper, as recorded
        grasp = [e["grasp_mm"] for e in tl.events if e["type"] == "grasp" and e["t_s"] <= pick["t_s"] + 0.5][-1]
        assert np.allclose(scene.view.grasp, grasp)  # the grasp offset, from the stream's grasp event
        scene.show(tl.duration_s, jump=True)
        assert scene.view.nodes.holes[0].peg.visible == tl.state_at(tl.duration_s)["insertions"][0]["inserted"]
    finally:
        scene.close()


def _trail_segments(scene: PlaybackScene) -> dict[str, int]:
    out = {}
    for m, tr in scene.view.trails.items():
        out[m] = sum(len(h.points) for h in tr.frozen) + (len(tr.live.points) if tr.live.visible else 0)
    return out


def test_a_seek_redraws_the_tool_paths_up_to_the_playhead(golden):
    """Played to the end, or sought there (forward, back, forward), the same paths:
    the sniffer's spiral and edge pattern and the peg's passes come back after a seek."""
    tl = Timeline(read(golden("calibrate-sniff")))
    scene = PlaybackScene(tl, port=0)
    try:
        scene.rebuild()
        for t in np.linspace(0.0, tl.duration_s, 40):
            scene.show(float(t))
        played = _trail_segments(scene)
        assert played["sniffer"] > 0 and played["gripper"] > 0
        scene.show(0.5 * tl.duration_s, jump=True)  # back: a rebuild
        mid = _trail_segments(scene)
        assert 0 < sum(mid.values()) <= sum(played.values())
        scene.show(tl.duration_s, jump=True)
        assert _trail_segments(scene) == played
    finally:
        scene.close()


class Wall:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def test_play_pause_seek_step_speed_loop(golden):
    golden("insert")
    wall = Wall()
    pb = Playback(SessionStore(golden("insert").parent), viewer=False, clock=wall, animate=False)
    with pytest.raises(NoPlayback):
        pb.pause()
    st = pb.load("insert", speed=2.0, start_s=1.0)
    assert st["status"] == "playing" and st["t_s"] == 1.0 and st["at"]["t_s"] == 1.0
    wall.t += 1.5
    assert pb.tick() == pytest.approx(4.0)  # 1.5 wall s at 2x
    pb.pause()
    wall.t += 10
    assert pb.state()["t_s"] == pytest.approx(4.0) and pb.state()["status"] == "paused"
    nxt = pb.tl.next_time(4.0)
    assert pb.step()["t_s"] == pytest.approx(nxt) and pb.status == "paused"
    assert pb.step(-1)["t_s"] < nxt
    assert pb.seek(20.0)["t_s"] == 20.0
    with pytest.raises(ValueError, match="outside the recording"):
        pb.seek(pb.tl.duration_s + 5)
    for bad in (0.1, 9.0, 0.0):
        with pytest.raises(ValueError, match="1/8 to 8"):
            pb.set_speed(bad)
    pb.set_speed(0.125)
    pb.resume()
    wall.t += 8
    assert pb.tick() == pytest.approx(21.0)
    pb.set_speed(8.0)
    wall.t += 100  # far past the end
    assert pb.state()["status"] == "ended" and pb.state()["t_s"] == pytest.approx(pb.tl.duration_s)
    pb.resume()  # from the start again
    assert pb.state()["t_s"] == 0.0
    pb.set_loop(True)
    wall.t += (pb.tl.duration_s + 3.0) / 8.0
    assert pb.tick() == pytest.approx(3.0, abs=1e-6) and pb.status == "playing"  # wrapped
    assert pb.stop()["status"] == "stopped"
    pb.close()



def test_playback_api_never_touches_the_live_cell(app_with, golden, tmp_path):
    data = tmp_path / "data"
    golden("insert", data / "recordings")
    with app_with(data_dir=data) as c:
        assert_problem(c.post("/api/playback/pause"), 409, "no-playback")
        assert (c.get("/api/playback")).json()["status"] == "stopped"
        cell0 = (c.get("/api/cell")).json()
        seq0 = c.app.state.bus.last_seq
        r = c.post("/api/playback", json={"session": "insert", "speed": 4, "start_s": 2.5, "play": False})
        assert r.status_code == 200, r.text
        st = r.json()
        assert st["status"] == "paused" and st["t_s"] == 2.5 and st["speed"] == 4.0 and st["session"] == "insert"
        assert set(st["at"]["modules"]) == {"gripper", "sniffer"}
        tl = (c.get("/api/playback/timeline")).json()
        assert tl["markers"] and tl["duration_s"] == st["duration_s"]
        assert {"command", "insertion_result"} <= {m["type"] for m in tl["markers"]}
        assert (c.post("/api/playback/seek", json={"t_s": 30.0})).json()["t_s"] == 30.0
        stepped = (c.post("/api/playback/step")).json()
        assert stepped["t_s"] > 30.0 and stepped["status"] == "paused"
        assert (c.post("/api/playback/step", json={"direction": -1})).json()["t_s"] < stepped["t_s"]
        assert (c.post("/api/playback/resume")).json()["status"] == "playing"
        assert (c.post("/api/playback/speed", json={"speed": 0.125})).json()["speed"] == 0.125
        assert (c.post("/api/playback/loop", json={"loop": True})).json()["loop"] is True
        assert (c.post("/api/playback/pause")).json()["status"] == "paused"
        for body in ({"speed": 16}, {"speed": 0.1}, {"speed": "fast"}):
            assert_problem(c.post("/api/playback/speed", json=body), 422, "validation-error")
        assert_problem(c.post("/api/playback", json={"session": "insert", "speed": 9}), 422)
        assert_problem(c.post("/api/playback", json={"session": "insert", "start_s": 1e6}), 422)
        assert_problem(c.post("/api/playback", json={"session": "nope"}), 404, "not-found")
        assert_problem(c.post("/api/playback/seek", json={"t_s": -1}), 422)
        assert_problem(c.post("/api/playback/step", json={"direction": 2}), 422)
        assert (c.post("/api/playback/stop")).json()["status"] == "stopped"
        cell1 = (c.get("/api/cell")).json()
        assert cell1["t_s"] == cell0["t_s"] and cell1["modules"] == cell0["modules"]
        assert c.app.state.bus.last_seq == seq0  # nothing reached the live cell's stream


def test_a_square_peg_recording_plays_back_true_to_shape(session):
    """A prism cell's recording in the playback viewer: the held peg a prism at the
    angle its last grasp event gives (the turn before the second pass), the peg left
    in its hole at the end."""
    import viser
    path = session(("calibrate", {"module": "gripper", "points_per_beam": None}), ("insert", {"hole": 1}),
                   scenario="square-peg", seed=5)
    tl = Timeline(read(path))
    scene = PlaybackScene(tl, port=0)
    try:
        scene.rebuild()
        turn = next(e for e in tl.events if e["type"] == "turn")
        t = turn["t_s"] + turn["duration_s"] + 0.2
        scene.show(t, jump=True)
        peg = scene.view.nodes.modules["gripper"].peg
        assert isinstance(peg, viser.MeshHandle) and peg.visible
        deg = [e["part_deg"] for e in tl.events if e["type"] == "grasp" and e["t_s"] <= t][-1]
        a = np.radians(deg)
        assert peg.wxyz == pytest.approx([np.cos(a / 2), 0, 0, np.sin(a / 2)], abs=1e-7)
        scene.show(tl.duration_s, jump=True)
        assert scene.view.nodes.holes[1].peg.visible == tl.state_at(tl.duration_s)["insertions"][0]["inserted"]
    finally:
        scene.close()


def test_a_motion_the_estop_cut_ends_the_timeline_at_the_stop(tmp_path):
    """A 5 s jog cut by the e-stop 0.5 s in: playback (and so its scrubber, the MCAP
    and the viser export) ends where the session did, not 4.5 s later where the
    jog was planned to end (the review found 71.8 s against the session's 68.4)."""
    from .conftest import offline, run
    from .test_verify import StopAt

    host, rec = offline(tmp_path)
    host.pacer = StopAt(host, None)
    run(host, "reset", scenario="paper-1993", seed=4)  # the new cell takes the pacer
    host.pacer.t_stop = 0.5
    run(host, "jog", module="gripper", delta_mm=[0.0, 200.0, 0.0], target_mm=None, speed_mm_s=40.0)
    path = rec.current_path
    rec.close()
    r = read(path)
    jog = next(e for e in r.events if e["type"] == "motion")
    assert jog["duration_s"] > 4.0 and any(e["type"] == "estop_stop" for e in r.events)
    tl = Timeline(r)
    assert tl.duration_s == pytest.approx(r.duration_s) and tl.duration_s < jog["t_s"] + 1.0
