"""Regenerate the golden recordings of tests/golden/ (regression tests of the twin).

    .venv/bin/python tests/golden/make_golden.py          # rewrite every *.jsonl here
    .venv/bin/python tests/golden/make_golden.py insert   # just one

Each golden file is a session recorded exactly as the server records one: the
server's CellHost runs the commands (the `command` / `command_result` / `error`
events of the API), the server's Recorder writes the file. Only the pacing is
instant, and the e-stop of `estop.jsonl` lands at a chosen simulated time
instead of a wall-clock moment. The header's id and wall-clock stamps are then
fixed, so that a regeneration that changes no physics changes no byte.

CI verifies them (tests/recording/test_golden.py runs `workcell replay --verify`
on each). When a change to the twin's core changes what the cell does (a new
random draw, another motion profile, a different estimate), that test fails and
names the first event that differs: if the change is intended, run this script
and commit the new files with the change, saying why they changed.
"""

from __future__ import annotations

import json
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from server.hosting.bus import EventBus  # noqa: E402
from server.hosting.host import CellHost  # noqa: E402
from server.hosting.pacing import WallPacer  # noqa: E402
from server.hosting.scenarios import ScenarioRegistry  # noqa: E402
from server.sessions.format import chained  # noqa: E402
from server.sessions.recorder import Recorder  # noqa: E402
from twin.events import Interrupted  # noqa: E402

HERE = Path(__file__).resolve().parent
CALLER = {"host": "127.0.0.1", "authenticated": False}
FIXED_START = "2000-01-01T00:00:00.000Z"


class StopAt(WallPacer):
    """Instant pacing; a stop lands at simulated time `t_stop`: the e-stop, as the
    router's POST /api/estop would (its events published, the motion cut there), or
    a cancel, as DELETE /api/jobs/{id} of the running job would."""

    def __init__(self, host: CellHost, t_stop: float, cancel: bool = False):
        super().__init__(None)
        self.host, self.t_stop, self.cancel = host, t_stop, cancel

    def until(self, t_s: float) -> None:
        if self.t_stop is not None and t_s > self.t_stop and not self.stopping:
            t, self.t_stop = self.t_stop, None
            bus = self.host.bus
            if self.cancel:
                self.host.stop_current()
            else:
                self.host.engage_estop()
                bus.publish({"type": "command", "t_s": t, "command": "estop", "command_id": None, "job_id": None,
                             "params": {}, "caller": CALLER})
                bus.publish({"type": "estop", "t_s": t, "engaged": True, "cancelled_jobs": []})
            raise Interrupted(t)
        super().until(t_s)


def run(host: CellHost, name: str, job_id: str | None = None, **params) -> None:
    try:
        host.execute(name, params, CALLER, job_id)
    except Exception as err:  # recorded as an `error` event, as the API does
        print(f"  {name}: {type(err).__name__}: {err}")


def release(host: CellHost) -> None:
    host.bus.publish({"type": "command", "t_s": host.cell.t_s, "command": "estop_release", "command_id": None,
                      "job_id": None, "params": {}, "caller": CALLER})
    host.release_estop()
    host.bus.publish({"type": "estop", "t_s": host.cell.t_s, "engaged": False, "cancelled_jobs": []})


def calibrate_sniff(host: CellHost) -> None:
    """Server start on paper-1993 seed 7: calibrate, localize the sniffer and hole 1, jog, a refused put-back."""
    host.reset_cell("paper-1993", 7)
    run(host, "calibrate", module="gripper", points_per_beam=None)
    run(host, "localize_sniffer")
    run(host, "localize_hole", hole=1, guess_mm=None)
    run(host, "jog", module="sniffer", delta_mm=[10.0, -5.0, 0.0], target_mm=None, speed_mm_s=None)
    run(host, "put_back")


def insert(host: CellHost) -> None:
    """A reset from the API to seed 3, calibration, a whole insertion job, a peg localized and put back."""
    host.reset_cell("paper-1993", 1)
    run(host, "reset", scenario="paper-1993", seed=3)
    run(host, "calibrate", module="gripper", points_per_beam=3)
    run(host, "insert", job_id="golden-insertion-1", hole=0)
    run(host, "localize_peg")
    run(host, "put_back")


def estop(host: CellHost) -> None:
    """An e-stop lands during the calibration's beam passes; a jog up is refused; release; the jog again."""
    host.pacer = StopAt(host, t_stop=5.6)
    host.reset_cell("paper-1993", 5)
    run(host, "calibrate", module="gripper", points_per_beam=None)
    run(host, "jog", module="gripper", delta_mm=None, target_mm=[None, None, 80.0], speed_mm_s=20.0)
    release(host)
    run(host, "jog", module="gripper", delta_mm=None, target_mm=[None, None, 80.0], speed_mm_s=20.0)


def cancel(host: CellHost) -> None:
    """An insertion job cancelled while it runs (cut where it is, no e-stop latched); then a jog."""
    pacer = host.pacer = StopAt(host, t_stop=None, cancel=True)  # the cell takes its pacer at the reset
    host.reset_cell("paper-1993", 9)
    run(host, "calibrate", module="gripper", points_per_beam=3)
    pacer.t_stop = host.cell.t_s + 9.0
    run(host, "insert", job_id="golden-insertion-3", hole=2)
    run(host, "jog", module="sniffer", delta_mm=[0.0, 0.0, 5.0], target_mm=None, speed_mm_s=None)


def fig3(host: CellHost) -> None:
    """The Fig. 3 geometry (sniffer on the gripper), seed 11: calibrate and insert into hole 2."""
    host.reset_cell("paper-1993-fig3", 11)
    run(host, "calibrate", module="gripper", points_per_beam=None)
    run(host, "insert", job_id="golden-insertion-2", hole=2)


SESSIONS: dict[str, Callable[[CellHost], None]] = {
    "calibrate-sniff": calibrate_sniff, "insert": insert, "estop": estop, "cancel": cancel, "fig3": fig3}


def fix_stamps(lines: list[str], name: str) -> list[str]:
    """The id and wall-clock stamps fixed, the lines chained again (the chain starts
    from the id and start: `format.chain_seed`)."""
    objs = []
    for line in lines:
        obj = json.loads(line)
        if "format" in obj:
            obj["id"], obj["started_at"] = name, FIXED_START
        if obj.get("type") == "recording_end":
            obj["ended_at"] = FIXED_START
        objs.append(obj)
    return chained(objs)


def make(name: str) -> Path:
    with tempfile.TemporaryDirectory() as tmp:
        host = CellHost(EventBus(), ScenarioRegistry(REPO / "scenarios"), time_scale=None)
        recorder = Recorder(Path(tmp))
        recorder.attach(host.bus, host)
        SESSIONS[name](host)
        path = recorder.current_path
        recorder.close("golden")
        files = sorted(Path(tmp).glob("*.jsonl"), key=lambda p: p.stat().st_mtime_ns)
        assert path in files, files
        lines = path.read_text(encoding="utf-8").splitlines()
    out = HERE / f"{name}.jsonl"
    out.write_text("".join(fix_stamps(lines, name)), encoding="utf-8")
    return out


def main(argv: list[str]) -> int:
    names = argv or list(SESSIONS)
    for name in names:
        if name not in SESSIONS:
            print(f"make_golden: unknown session {name!r}; known: {', '.join(SESSIONS)}", file=sys.stderr)
            return 2
        print(f"{name}:")
        out = make(name)
        print(f"  wrote {out.relative_to(REPO)} ({out.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
