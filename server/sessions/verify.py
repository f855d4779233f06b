"""`workcell replay --verify`: re-execute a recording's commands on a fresh cell
with the recorded scenario and seed, record the re-run with the same recorder,
and compare the two event by event.

The re-run goes through the server's own path (`CellHost.execute`: the same
`command`, `command_result` and `error` events) on an instant pacer. Where the
recorded session was stopped (an e-stop, a cancelled job) the pacer stops the
re-run at the same motion and the same simulated time; the recorded e-stop
engage/release events are applied in their place.

Compared: every event the cell and its commands produce, after the same JSON
rounding the recording used (`twin.recording.normalize`), floats equal to
`REL_TOL`. Ignored: fields that legitimately differ between runs (`seq`,
`command_id`, `job_id`, wall-clock stamps) and events that are not the cell's
(jobs, campaigns, the e-stop's own command events). A cut recording is compared
up to its cut.
"""

from __future__ import annotations

import math
import re
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from server.hosting.bus import EventBus
from server.hosting.commands import COMMANDS
from server.hosting.host import CellHost
from server.hosting.pacing import WallPacer
from server.sessions.format import Recording, normalize, read, scenario_of
from server.sessions.recorder import Recorder
from twin.errors import UnknownName
from twin.events import Interrupted
from twin.scenario import Scenario

IGNORED_KEYS = frozenset({"seq", "command_id", "job_id", "started_at", "ended_at", "created_at", "finished_at",
                          "elapsed_s"})
NOT_THE_CELLS = frozenset({"job", "job_progress", "estop", "history_gap", "refused"})  # (the server's, not the cell's)
MOVEMENTS = frozenset({"motion", "dwell", "path"})
REL_TOL = 1e-9
_T_RE = re.compile(r"t = (-?[0-9.]+) s")


class OneScenario:
    """A scenario registry that knows one scenario: the recorded one."""

    def __init__(self, name: str, scenario: Scenario):
        self.name, self.scenario = name, scenario

    def names(self) -> list[str]:
        return [self.name]

    def path(self, name: str):
        if name != self.name:
            raise UnknownName("scenario", name, [self.name])
        return Path(f"{name}.toml")

    def load(self, name: str, overrides: dict | None = None) -> Scenario:
        self.path(name)
        return self.scenario


class ReplayPacer(WallPacer):
    """Instant, except that it stops the command where the recording says it was
    stopped: at the k-th paced movement, at simulated time t."""

    def __init__(self):
        super().__init__(None)
        self.plan: tuple[int, float] | None = None
        self.calls = 0

    def arm(self, plan: tuple[int, float] | None, reason: str) -> None:
        self.plan, self.calls, self._reason = plan, 0, reason

    def until(self, t_s: float) -> None:
        self.calls += 1
        if self.plan is not None and self.calls >= self.plan[0]:
            k, t_stop = self.plan
            self.plan = None
            self.reason = self._reason
            raise Interrupted(t_stop)


def comparable(ev: dict) -> bool:
    kind = ev.get("type")
    if kind in NOT_THE_CELLS or kind == "recording_end":
        return False
    if kind in ("command", "command_result", "error"):
        return ev.get("command") in COMMANDS
    return True


def _span(events: list[dict], i: int) -> list[dict]:
    """The recorded events of the command at i, up to its result or error."""
    cid = events[i].get("command_id")
    out = []
    for ev in events[i + 1:]:
        out.append(ev)
        if ev.get("type") in ("command_result", "error") and ev.get("command_id") == cid:
            break
    return out


def _stop_plan(span: list[dict]) -> tuple[tuple[int, float] | None, str, bool]:
    """(stop at movement k, at t), the pacer's stop reason, cancelled-before-start."""
    moves = 0
    end = span[-1] if span and span[-1].get("type") == "error" else None
    problem = (end or {}).get("problem") or {}
    reason = "cancelled" if str(problem.get("type", "")).endswith("/cancelled") else "e-stop"
    before_start = "before it started" in str(problem.get("detail", ""))
    for ev in span:
        if ev.get("type") in MOVEMENTS:
            moves += 1
        elif ev.get("type") == "estop_stop":
            return (max(moves, 1), float(ev["t_s"])), reason, before_start
    # stopped in a wait with no motion to cut (a dwell, the spiral's pacing): the last movement's
    # pacing raised, and only the error's message says when (to the millisecond: all it shows)
    m = _T_RE.search(str(problem.get("detail", "")))
    if end is not None and m and str(problem.get("type", "")).endswith(("/estop", "/cancelled")):
        return (max(moves, 1), float(m.group(1))), reason, before_start
    return None, reason, before_start


def _starts_with_reset_command(events: list[dict]) -> bool:
    return bool(events) and events[0].get("type") == "command" and events[0].get("command") == "reset"


def rerun(rec: Recording, folder: Path) -> Recording:
    """Re-execute the recorded commands, recording the re-run into `folder`."""
    sc = scenario_of(rec.header)
    name = rec.scenario_name
    host = CellHost(EventBus(history=16), OneScenario(name, sc), time_scale=None)
    pacer = ReplayPacer()
    host.pacer = pacer
    events = rec.events
    if _starts_with_reset_command(events):
        host.reset_cell(name, rec.seed)  # a cell before the session, for its reset command to act on
    recorder = Recorder(folder)
    recorder.attach(host.bus, host)
    if not _starts_with_reset_command(events):
        host.reset_cell(name, rec.seed)  # the session began with the server (or the verify) itself
    for i, ev in enumerate(events):
        kind = ev.get("type")
        if kind == "estop":
            (host.engage_estop if ev.get("engaged") else host.release_estop)()
        elif kind == "command" and ev.get("command") in COMMANDS:
            plan, reason, before_start = _stop_plan(_span(events, i))
            pacer.arm(plan, reason)
            cancelled = threading.Event()
            if before_start and reason == "cancelled":
                cancelled.set()
            try:
                host.execute(ev["command"], dict(ev.get("params") or {}), ev.get("caller") or {}, ev.get("job_id"),
                             cancelled=cancelled)
            except Exception:  # an error event was published, as in the recording
                pass
    path = recorder.current_path
    recorder.close("verify")
    return read(path)


# ---- comparison ------------------------------------------------------------------------------------
def _strip(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in IGNORED_KEYS}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Where two normalized values differ (paths like `from_mm[0]`), floats to REL_TOL."""
    if isinstance(a, bool) or isinstance(b, bool):
        return [] if a is b else [f"{path or '(value)'}: {a!r} != {b!r}"]
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if a == b or math.isclose(a, b, rel_tol=REL_TOL, abs_tol=REL_TOL):
            return []
        return [f"{path or '(value)'}: {a!r} != {b!r}"]
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in list(a) + [k for k in b if k not in a]:
            where = f"{path}.{k}" if path else k
            if k not in a or k not in b:
                out.append(f"{where}: {'missing in the re-run' if k not in b else 'not in the recording'}")
            else:
                out += differences(a[k], b[k], where)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} items != {len(b)} items"]
        return [d for j, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{j}]")]
    return [] if a == b else [f"{path or '(value)'}: {a!r} != {b!r}"]


@dataclass
class Verdict:
    ok: bool
    compared: int
    recording: Recording
    index: int | None = None  # position of the first differing event in the recording's events
    recorded: dict | None = None
    replayed: dict | None = None
    diffs: list[str] = field(default_factory=list)
    note: str = ""

    @property
    def line(self) -> int | None:
        """The 1-based line of the recording file that holds the differing event."""
        return None if self.index is None else self.index + 2


def verify(path: str | Path) -> Verdict:
    rec = read(path)
    if rec.damaged_line is not None:  # an audit trail with a corrupt line is not to be trusted past it
        return Verdict(False, 0, rec, None, None, None,
                       [f"line {rec.damaged_line} is damaged (not a JSON event): the recording cannot be "
                        f"trusted from there on ({len(rec.events)} events before it)"])
    with tempfile.TemporaryDirectory(prefix="workcell-verify-") as tmp:
        again = rerun(rec, Path(tmp))
    want = [(i, e) for i, e in enumerate(rec.events) if comparable(e)]
    got = [e for e in again.events if comparable(e)]
    n = len(want)
    for j, (i, e) in enumerate(want):
        if j >= len(got):
            return Verdict(False, j, rec, i, e, None, ["the re-run ended before this event"])
        a, b = _strip(normalize(e)), _strip(normalize(got[j]))
        if j == 0 and _starts_with_reset_command([e]):
            for k in ("t_s", "prev_cell_t_s"):  # the time of the cell before the session, not of this one
                a.pop(k, None)
                b.pop(k, None)
        diffs = differences(a, b)
        if diffs:
            return Verdict(False, j, rec, i, e, got[j], diffs)
    note = ""
    if len(got) > n:
        if not rec.cut:
            extra = got[n]
            why = f"the re-run has {len(got) - n} more event(s), from a {extra.get('type')!r} at t = {extra.get('t_s')}"
            return Verdict(False, n, rec, None, None, extra, [why])
        note = f"the recording was cut: compared the {n} events before the cut"
    elif rec.cut:
        note = "the recording was cut (no end line)"
    return Verdict(True, n, rec, note=note)
