"""server.recorder on the server's own CellHost (instant): what goes into a recording, when."""

from __future__ import annotations

import json

import pytest

from server.errors import SessionInUse
from server.sessions.format import SessionStore, read, scenario_of

from .conftest import offline, run


def lines(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_every_event_is_on_disk_as_it_happens(tmp_path):
    host, rec = offline(tmp_path)
    path = rec.current_path
    seen = []
    host.bus.subscribe(lambda ev: seen.append(ev["seq"]))
    run(host, "jog", module="gripper", delta_mm=[5.0, 0.0, 0.0], target_mm=None, speed_mm_s=None)
    on_disk = [e.get("seq") for e in lines(path)[1:]]
    assert on_disk[0] == 1 and on_disk[-len(seen):] == seen  # the reset, then this command's events, in order
    types = [e["type"] for e in lines(path)[1:]]
    assert types[:3] == ["reset", "command", "motion"] and types[-1] == "command_result"
    assert "truth" not in types  # the recorder adds nothing of the live cell: the stream carries it all
    rec.close()


def test_commands_carry_their_parameters_and_who_sent_them(session):
    path = session(("localize_hole", {"hole": 1, "guess_mm": None}))
    cmd = next(e for e in read(path).events if e["type"] == "command")
    assert cmd["command"] == "localize_hole" and cmd["params"] == {"hole": 1, "guess_mm": None}
    assert cmd["caller"] == {"host": "test", "authenticated": False}


def test_estimates_beside_the_truth_errors_and_results_are_recorded(session):
    path = session(("calibrate", {"module": "gripper", "points_per_beam": 3}), ("insert", {"hole": 0}),
                   ("put_back", {}))
    evs = read(path).events
    kinds = {e["type"] for e in evs}
    assert {"motion", "switch", "estimate", "insertion_result", "error", "dwell", "pick", "grasp"} <= kinds
    est = next(e for e in evs if e["type"] == "estimate" and e.get("what") == "sniffer")
    assert {"estimate", "truth", "error_um"} <= set(est)
    err = next(e for e in evs if e["type"] == "error")
    assert err["command"] == "put_back" and err["problem"]["status"] == 409
    grasp = [e for e in evs if e["type"] == "grasp"]
    # the pin taken and put back, the peg caught and left in its hole: each change of grasp, with its offset
    assert [g["holding"] for g in grasp][:4] == ["pin", "none", "peg", "none"]
    assert all(len(e["grasp_mm"]) == 2 for e in grasp)


def test_each_reset_starts_a_new_recording_with_its_scenario_and_seed(tmp_path):
    host, rec = offline(tmp_path, seed=7)
    first = rec.current_path
    run(host, "reset", scenario="paper-1993-fig3", seed=11)
    second = rec.current_path
    assert second != first
    old, new = read(first), read(second)
    assert not old.cut and old.end["reason"] == "reset" and old.seed == 7
    assert new.seed == 11 and new.scenario_name == "paper-1993-fig3"
    assert scenario_of(new.header) == host.cell.scenario  # the whole scenario, validated again
    assert [e["type"] for e in new.events[:2]] == ["command", "reset"]  # the reset's command opens it
    rec.close()
    assert [e["type"] for e in read(second).events][-1] == "command_result"
    assert SessionStore(tmp_path).ids() == sorted([first.stem, second.stem])  # old ones are kept


def test_a_recording_after_a_reset_runs_on_the_new_cell_s_clock(tmp_path):
    """A reset at t = 68 s: the new recording starts at 0 (its opening command too, with
    the old cell's time kept beside it), and lasts as long as its own events."""
    from server.sessions.playstate import Timeline

    host, rec = offline(tmp_path, seed=7)
    run(host, "jog", module="gripper", delta_mm=[300.0, 0.0, 0.0], speed_mm_s=5.0)  # 60 s of the first cell
    t_old = host.cell.t_s
    assert t_old > 50
    run(host, "reset", scenario="paper-1993", seed=9)
    run(host, "jog", module="gripper", delta_mm=[10.0, 0.0, 0.0])
    t_new = host.cell.t_s
    rec.close()
    new = read(rec.store.path(rec.store.ids()[-1]))
    cmd = new.events[0]
    assert cmd["type"] == "command" and cmd["command"] == "reset"
    assert cmd["t_s"] == 0.0 and cmd["prev_cell_t_s"] == pytest.approx(t_old)
    assert max(e["t_s"] for e in new.events) == pytest.approx(t_new)
    tl = Timeline(new)
    assert tl.duration_s == pytest.approx(t_new) and tl.markers()[-1]["type"] != "reset"


def test_a_failed_reset_stays_in_the_current_recording(tmp_path):
    host, rec = offline(tmp_path)
    path = rec.current_path
    run(host, "reset", scenario="no-such-scenario", seed=1)
    assert rec.current_path == path
    evs = read(path).events
    assert [e["type"] for e in evs[-2:]] == ["command", "error"] and evs[-1]["problem"]["status"] == 404
    rec.close()


def test_the_recording_being_written_cannot_be_deleted(tmp_path):
    host, rec = offline(tmp_path)
    live = rec.current_path.stem
    with pytest.raises(SessionInUse):
        rec.delete(live)
    run(host, "reset", scenario="paper-1993", seed=2)
    rec.delete(live)
    assert live not in rec.store.ids()
    rec.close()


def test_an_unwritable_folder_never_breaks_the_cell(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the folder should be")
    host, rec = offline(blocker / "recordings")
    assert rec.current_path is None and rec.failed
    r = run(host, "jog", module="gripper", delta_mm=[1.0, 0.0, 0.0], target_mm=None, speed_mm_s=None)
    assert isinstance(r, dict) and r["module"] == "gripper"
