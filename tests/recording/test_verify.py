"""server.verify on sessions stopped in awkward places: the re-run must stop the same
way (an e-stop in a dwell, a job cancelled before it started), and differences are
found where they are."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from server.hosting.pacing import WallPacer
from server.sessions.format import chained, read
from server.sessions.verify import differences, verify
from twin.events import Interrupted

from .conftest import CALLER, GOLDEN, offline, run, serve
from .test_golden import workcell

V2 = Path(__file__).parent / "data" / "estop-v2.jsonl"


def estop_events(bus, t: float, engaged: bool) -> None:
    """What POST /api/estop (and /release) publish: its command, then the e-stop's event."""
    bus.publish({"type": "command", "t_s": t, "command": "estop" if engaged else "estop_release", "command_id": None,
                 "job_id": None, "params": {}, "caller": CALLER})
    bus.publish({"type": "estop", "t_s": t, "engaged": engaged, "cancelled_jobs": []})


class StopAt(WallPacer):
    def __init__(self, host, t_stop: float):
        super().__init__(None)
        self.host, self.t_stop = host, t_stop

    def until(self, t_s: float) -> None:
        if self.t_stop is not None and t_s > self.t_stop:
            t, self.t_stop = self.t_stop, None
            self.host.engage_estop()
            estop_events(self.host.bus, t, True)
            raise Interrupted(t)


def test_an_estop_in_a_dwell_is_re_run_the_same(tmp_path):
    host, rec = offline(tmp_path)
    pacer = host.pacer = StopAt(host, None)
    run(host, "reset", scenario="paper-1993", seed=4)  # the new cell takes the pacer
    pacer.t_stop = 0.1  # inside the first dwell (taking the calibration pin, 0 to 0.3 s)
    err = run(host, "calibrate", module="gripper", points_per_beam=None)
    assert "stopped at t = 0.100 s" in str(err)
    host.release_estop()
    estop_events(host.bus, host.cell.t_s, False)
    run(host, "jog", module="gripper", delta_mm=[0.0, 5.0, 0.0], target_mm=None, speed_mm_s=None)
    path = rec.current_path
    rec.close()
    dwell = next(e for e in read(path).events if e["type"] == "dwell")
    assert dwell["t_s"] < 0.1 < dwell["t_s"] + dwell["duration_s"]  # the stop landed inside the dwell
    v = verify(path)
    assert v.ok, (v.diffs, v.recorded, v.replayed)


def test_a_job_cancelled_before_it_started_is_re_run_the_same(tmp_path):
    host, rec = offline(tmp_path)
    run(host, "calibrate", module="gripper", points_per_beam=3)
    gone = threading.Event()
    gone.set()
    try:
        host.execute("insert", {"hole": 0}, CALLER, "job-1", cancelled=gone)
    except Exception as err:
        assert "cancelled before it started" in str(err)
    run(host, "localize_sniffer")
    path = rec.current_path
    rec.close()
    assert verify(path).ok


def test_a_session_begun_by_a_reset_after_time_has_passed_verifies(tmp_path):
    """Every session but the server's first begins with a reset, its command stamped
    with the old cell's time (`prev_cell_t_s`): the re-run's old cell is a fresh
    one, at 0, and that is not a difference (it failed every such session)."""
    host, rec = offline(tmp_path)
    run(host, "jog", module="gripper", delta_mm=[0.0, 50.0, 0.0], target_mm=None, speed_mm_s=None)
    first = rec.current_path
    run(host, "reset", scenario="paper-1993", seed=4)
    run(host, "jog", module="gripper", delta_mm=[0.0, 5.0, 0.0], target_mm=None, speed_mm_s=None)
    path = rec.current_path
    rec.close()
    assert path != first and read(path).events[0]["prev_cell_t_s"] > 0
    v = verify(path)
    assert v.ok, (v.diffs, v.recorded, v.replayed)


def test_a_missing_event_is_found(session, tmp_path):
    path = session(("jog", {"module": "sniffer", "delta_mm": [5.0, 0.0, 0.0], "target_mm": None,
                            "speed_mm_s": None}))
    lines = path.read_text().splitlines()
    k = next(i for i, x in enumerate(lines) if '"type":"motion"' in x)
    del lines[k]
    bad = tmp_path / "bad.jsonl"
    bad.write_text("".join(chained([json.loads(x) for x in lines])))  # chained again: the re-run finds it
    v = verify(bad)
    assert not v.ok and v.line == k + 1 and v.replayed["type"] == "motion"


def test_differences_name_paths_and_ignore_float_noise():
    a = {"t_s": 1.0, "p": [1.0, 2.0], "x": {"y": True}}
    assert differences(a, json.loads(json.dumps(a))) == []
    assert differences(a, {**a, "t_s": 1.0 + 1e-12}) == []
    assert differences(a, {**a, "p": [1.0, 2.1]}) == ["p[1]: 2.0 != 2.1"]
    assert differences(a, {**a, "x": {"y": 1}}) == ["x.y: True != 1"]
    assert differences(a, {"t_s": 1.0, "p": [1.0, 2.0]}) == ["x: missing in the re-run"]


# ---- tampering: the chain finds an edit where it is; the re-run finds what a re-chained file hides ---------
@pytest.fixture(scope="module")
def door(tmp_path_factory) -> Path:
    """A session through the API with the door's events: refusals (an unknown hole,
    an insertion under the e-stop), an e-stop and its release, a jog it refused."""
    data = tmp_path_factory.mktemp("door") / "data"
    with serve(data) as c:
        live = c.get("/api/sessions").json()["recording"]
        assert c.post("/api/calibration/beams", json={"module": "gripper", "points_per_beam": 3}).status_code == 200
        assert c.post("/api/insertions", json={"hole": 99}).status_code == 404
        assert c.post("/api/estop").status_code == 200
        assert c.post("/api/insertions", json={"hole": 1}).status_code == 409
        assert c.post("/api/modules/sniffer/jog", json={"dx_mm": 5}).status_code == 409
        assert c.post("/api/estop/release").status_code == 200
        assert c.post("/api/modules/sniffer/jog", json={"dx_mm": 5}).status_code == 200
    return data / "recordings" / f"{live}.jsonl"


def _lines(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines()]


def _write(tmp_path: Path, objs: list[dict], rechain: bool) -> Path:
    """A tampered copy: chained again (as one who knows the format would), or with the chains as they were."""
    p = tmp_path / f"tampered-{'rechained' if rechain else 'as-is'}.jsonl"
    p.write_text("".join(chained(objs)) if rechain else "".join(json.dumps(o) + "\n" for o in objs))
    return p


def test_the_door_session_verifies(door):
    kinds = [e["type"] for e in read(door).events]
    assert kinds.count("refused") == 2 and kinds.count("estop") == 2
    v = verify(door)
    assert v.ok and v.chained and not v.note, (v.diffs, v.line, v.recorded, v.replayed)
    assert v.compared == sum(1 for e in read(door).events if e["type"] not in ("job", "job_progress"))


def _rewrite_callers(objs):
    return [{**o, "caller": {"host": "10.6.6.6", "authenticated": True, "origin": None, "user_agent": "x"}}
            if o.get("type") == "command" else o for o in objs]


def _delete_door_events(objs):
    return [o for o in objs if o.get("type") not in ("estop", "refused")]


def _forge_refused(objs):
    k = next(n for n, o in enumerate(objs) if o.get("type") == "command" and o.get("command") == "estop")
    forged = {"type": "refused", "t_s": objs[k - 1]["t_s"], "command": "jog",
              "params": {"module": "gripper", "delta_mm": [0.0, 1.0, 0.0]}, "caller": objs[k]["caller"],
              "problem": {"type": "/problems/cell-busy", "title": "The cell is busy with another command",
                          "status": 409, "detail": "jog: the cell is busy"}}
    return objs[:k] + [forged] + objs[k:]


def _first_changed(before: list[dict], after: list[dict]) -> int:
    """The 1-based line where two versions of a file part."""
    return next(n for n, (a, b) in enumerate(zip(before, after), start=1) if a != b)


@pytest.mark.parametrize("tamper", [_rewrite_callers, _delete_door_events, _forge_refused],
                         ids=["every caller rewritten", "every estop and refused deleted", "a refused forged"])
def test_each_tampering_fails_verify_at_its_line(door, tmp_path, tamper):
    """The issue's three: each passed ("all 342 events match"). With the chains as
    they were, the chain breaks at the first line touched."""
    before = _lines(door)
    after = tamper(before)
    line = _first_changed(before, after)
    v = verify(_write(tmp_path, after, rechain=False))
    assert not v.ok and v.line == line and v.recording.damaged_line == line, (v.line, line, v.diffs)
    assert "chain" in v.recording.damage  # (a forged line has none; an edited one, its old one)
    proc = workcell("replay", "--verify", str(_write(tmp_path, after, rechain=False)))
    assert proc.returncode == 1 and proc.stdout.startswith(f"MISMATCH {tmp_path}/tampered-as-is.jsonl: line {line} "
                                                           f"is damaged"), proc.stdout


def test_a_rechained_deletion_of_the_estop_events_fails_at_the_estop(door, tmp_path):
    """Chained again, the file holds together; the re-run does not: the e-stop's
    command is not followed by its event (the server writes both)."""
    before = _lines(door)
    after = [o for o in before if o.get("type") != "estop"]
    k = next(n for n, o in enumerate(after, start=1) if o.get("command") == "estop")
    v = verify(_write(tmp_path, after, rechain=True))
    assert not v.ok and v.line == k and "not followed by its `estop` event" in v.diffs[0], (v.line, k, v.diffs)


def test_a_rechained_forged_refusal_fails_at_its_line(door, tmp_path):
    """A refusal that the cell was not busy to give: the re-run, idle there, gives none."""
    before = _lines(door)
    after = _forge_refused(before)
    line = _first_changed(before, after)
    v = verify(_write(tmp_path, after, rechain=True))
    assert not v.ok and v.line == line and v.recorded["type"] == "refused", (v.line, line, v.diffs)
    assert any("idle here in the re-run" in d for d in v.diffs)


def test_a_rechained_refusal_with_another_reason_fails_at_its_line(door, tmp_path):
    """The insertion into hole 99 was refused as an unknown hole; said to be another
    (or taken out and put back as another hole), the re-run's own refusal differs."""
    before = _lines(door)
    k = next(n for n, o in enumerate(before) if o.get("type") == "refused")
    after = [dict(o) for o in before]
    after[k]["problem"] = {**after[k]["problem"], "detail": "insert: the bin is empty"}
    v = verify(_write(tmp_path, after, rechain=True))
    assert not v.ok and v.line == k + 1 and any(d.startswith("problem.detail") for d in v.diffs), v.diffs


def test_a_rechained_deleted_release_fails(door, tmp_path):
    """Without its release the e-stop stays engaged in the re-run, and the last jog is refused there."""
    before = _lines(door)
    after = [o for o in before if not (o.get("command") == "estop_release" or
                                       (o.get("type") == "estop" and o.get("engaged") is False))]
    v = verify(_write(tmp_path, after, rechain=True))
    jog = max(n for n, o in enumerate(after) if o.get("type") == "command" and o.get("command") == "jog")
    assert not v.ok and v.line == jog + 2 and v.replayed["type"] == "error", (v.line, v.diffs)  # its first motion
    assert "the e-stop is engaged" in v.replayed["problem"]["detail"]


def test_a_format_2_recording_says_it_carries_no_chain():
    proc = workcell("replay", "--verify", str(V2))
    assert proc.returncode == 0 and "format 2: its lines carry no chain" in proc.stdout, proc.stdout


def test_a_damaged_line_is_the_headline_with_the_events_before_it(tmp_path):
    """The headline said "after 0 matching events" where its detail said 85."""
    lines = (GOLDEN / "insert.jsonl").read_text().splitlines()
    lines[86] = lines[86][:20] + "#"
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join(lines) + "\n")
    proc = workcell("replay", "--verify", str(bad))
    assert proc.returncode == 1
    assert proc.stdout.splitlines()[0] == (f"MISMATCH {bad}: line 87 is damaged (not a JSON event); "
                                           "the 85 events before it match"), proc.stdout
