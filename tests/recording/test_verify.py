"""server.verify on sessions stopped in awkward places: the re-run must stop the same
way (an e-stop in a dwell, a job cancelled before it started), and differences are
found where they are."""

from __future__ import annotations

import json
import threading

from server.hosting.pacing import WallPacer
from server.sessions.format import chained, read
from server.sessions.verify import differences, verify
from twin.events import Interrupted

from .conftest import CALLER, offline, run


class StopAt(WallPacer):
    def __init__(self, host, t_stop: float):
        super().__init__(None)
        self.host, self.t_stop = host, t_stop

    def until(self, t_s: float) -> None:
        if self.t_stop is not None and t_s > self.t_stop:
            t, self.t_stop = self.t_stop, None
            self.host.engage_estop()
            self.host.bus.publish({"type": "estop", "t_s": t, "engaged": True, "cancelled_jobs": []})
            raise Interrupted(t)


def test_an_estop_in_a_dwell_is_re_run_the_same(tmp_path):
    host, rec = offline(tmp_path)
    pacer = host.pacer = StopAt(host, None)
    run(host, "reset", scenario="paper-1993", seed=4)  # the new cell takes the pacer
    pacer.t_stop = 0.1  # inside the first dwell (taking the calibration pin, 0 to 0.3 s)
    err = run(host, "calibrate", module="gripper", points_per_beam=None)
    assert "stopped at t = 0.100 s" in str(err)
    host.release_estop()
    host.bus.publish({"type": "estop", "t_s": host.cell.t_s, "engaged": False, "cancelled_jobs": []})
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
