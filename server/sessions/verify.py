"""`workcell replay --verify`: re-execute a recording's commands on a fresh cell
with the recorded scenario and seed, record the re-run with the same recorder,
and compare the two event by event.

The re-run goes through the server's own path (`CellHost.execute`: the same
`command`, `command_result` and `error` events) on an instant pacer. Where the
recorded session was stopped (an e-stop, a cancelled job) the pacer stops the
re-run at the same motion and the same simulated time.

Compared, the first thing wrong by its place in the file being the verdict:

- the chain of every line (format 3: `format.read` stops at the first line off
  it, and that line is the verdict's unless something before it differs);
- every event the cell and its commands produce, in order, after the same JSON
  rounding the recording used (`normalize`), floats equal to `REL_TOL`;
- the door's events (`estop`, its commands, `refused`), in order, each issued
  again by the re-run from its own state (`_Door`): an e-stop's command engages
  or releases the re-run's cell and writes its `estop` event, as the router
  does (a recorded command without its event, or an event without its
  command, differs); a refusal is given again only where the re-run would give
  it (the cell busy: a command or job under way there; the e-stop: engaged
  there; an insertion: `CellHost.precheck_insert` refuses it with the same
  problem); its time must fall in the re-run's time of the command it came
  during (or now);
- a command stopped by an e-stop must have one engaged in the recording;
- every caller is of the form the server writes.

A caller, like the parameters, is an input of the re-run, not something it can
reproduce: what vouches for it is the chain (an edit without the chain
computed again breaks it). Not compared: fields that legitimately differ
between runs (`seq`, `command_id`, `job_id`, wall-clock stamps), the job
queue's bookkeeping (`job`, `job_progress`), the bus's `history_gap`, and
campaigns and sweeps (they do not move the cell). A cut recording is compared
up to its cut. A format 2 or 1 recording has no chain: it verifies on its
events alone, and the verdict says so.
"""

from __future__ import annotations

import math
import re
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from server.errors import problem_for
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
#: the server's own bookkeeping, not re-run: the job queue's states, the bus's gaps
NOT_COMPARED = frozenset({"job", "job_progress", "history_gap"})
#: events of the server's door, issued again by the re-run where the recording has them
SERVER_EVENTS = frozenset({"estop", "refused"})
ESTOP_COMMANDS = frozenset({"estop", "estop_release"})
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


def cell_event(ev: dict) -> bool:
    """An event of the cell or of its commands: the re-run gives it again, in order."""
    kind = ev.get("type")
    if kind in NOT_COMPARED or kind in SERVER_EVENTS or kind == "recording_end":
        return False
    if kind in ("command", "command_result", "error"):
        return ev.get("command") in COMMANDS
    return True


def server_event(ev: dict) -> bool:
    """An event of the server's door (an e-stop, its command, a refusal): the re-run
    issues it again where the recording has it, from its own state."""
    kind = ev.get("type")
    return kind in SERVER_EVENTS or (kind == "command" and ev.get("command") in ESTOP_COMMANDS)


def comparable(ev: dict) -> bool:
    return cell_event(ev) or server_event(ev)


def _span(events: list[dict], i: int) -> list[dict]:
    """The recorded events of the command at i, up to its result or error."""
    cid = events[i].get("command_id")
    out = []
    for ev in events[i + 1:]:
        out.append(ev)
        if ev.get("type") in ("command_result", "error") and ev.get("command_id") == cid:
            break
    return out


def _stop_plan(span: list[dict]) -> tuple[tuple[int, float] | None, str, bool, int | None]:
    """(stop at movement k, at t), the pacer's stop reason, cancelled-before-start, and
    the offset in `span` of the event that says it was stopped."""
    moves = 0
    end = span[-1] if span and span[-1].get("type") == "error" else None
    problem = (end or {}).get("problem") or {}
    reason = "cancelled" if str(problem.get("type", "")).endswith("/cancelled") else "e-stop"
    before_start = "before it started" in str(problem.get("detail", ""))
    for j, ev in enumerate(span):
        if ev.get("type") in MOVEMENTS:
            moves += 1
        elif ev.get("type") == "estop_stop":
            return (max(moves, 1), float(ev["t_s"])), reason, before_start, j
    # stopped in a wait with no motion to cut (a dwell, the spiral's pacing): the last movement's
    # pacing raised, and only the error's message says when (to the millisecond: all it shows)
    m = _T_RE.search(str(problem.get("detail", "")))
    if end is not None and m and str(problem.get("type", "")).endswith(("/estop", "/cancelled")):
        return (max(moves, 1), float(m.group(1))), reason, before_start, len(span) - 1
    return None, reason, before_start, None


def _engaged_by_then(events: list[dict], i: int) -> bool:
    """Whether the recording engages the e-stop while the command at i runs: an `estop`
    command after its start and before the next command of the cell (the router's
    events may land after the command's error)."""
    for ev in events[i + 1:]:
        if ev.get("type") == "command":
            if ev.get("command") == "estop":
                return True
            if ev.get("command") in COMMANDS:
                return False
    return False


def _starts_with_reset_command(events: list[dict]) -> bool:
    return bool(events) and events[0].get("type") == "command" and events[0].get("command") == "reset"


def _caller_ok(caller: Any) -> bool:
    """A caller as the server writes one (`server.api.deps._who`)."""
    return (isinstance(caller, dict) and isinstance(caller.get("authenticated"), bool)
            and (caller.get("host") is None or isinstance(caller.get("host"), str)))


@dataclass
class Rerun:
    recording: Recording  # the re-run, recorded
    findings: list[tuple[int, str]] = field(default_factory=list)  # (index in the recorded events, what is wrong)


class _Door:
    """The re-run's side of the server's door: it issues the e-stop's and the refusals'
    events again where the recording has them, from the re-run's own state (the
    e-stop's latch, the cell, whether a command or job was under way)."""

    def __init__(self, host: CellHost, events: list[dict], findings: list[tuple[int, str]]):
        self.host, self.events, self.findings = host, events, findings
        self.t_from = 0.0  # the re-run's cell time at the start of the last command
        self.running: str | None = None  # the command_id of a command whose end the recording has not yet shown
        self.jobs: dict[str, str] = {}  # job id -> its last status in the recording

    def at(self, i: int, ev: dict) -> dict:
        """`ev` with the re-run's time: its own if within the last command's time (a
        router's stamp is the cell's time as it was then), else the re-run's now."""
        t_now = self.host.cell.t_s
        t = ev.get("t_s")
        ok = isinstance(t, (int, float)) and self.t_from - REL_TOL <= t <= t_now + REL_TOL
        return {**{k: v for k, v in ev.items() if k != "seq"}, "t_s": t if ok else t_now}

    def busy(self) -> bool:
        return self.running is not None or any(s in ("queued", "running") for s in self.jobs.values())

    def command(self, i: int, ev: dict) -> None:
        """The e-stop's command: engaged or released here, both events published as the router does."""
        host, bus = self.host, self.host.bus
        engage = ev.get("command") == "estop"
        stamped = self.at(i, ev)
        if engage:
            host.engage_estop()
        bus.publish(stamped)
        if not engage:
            host.release_estop()
        recorded = next((e for e in self.events[i + 1:] if server_event(e)), {})
        if recorded.get("type") != "estop" or recorded.get("engaged") is not engage:
            self.findings.append((i, f"the e-stop's command is not followed by its `estop` event (engaged: "
                                     f"{str(engage).lower()}), as the server writes both"))
        cancelled = recorded.get("cancelled_jobs", []) if engage and recorded.get("type") == "estop" else []
        bus.publish({"type": "estop", "t_s": stamped["t_s"], "engaged": engage, "cancelled_jobs": cancelled})

    def refused(self, i: int, ev: dict) -> None:
        """A refusal at the door, issued again with the problem the re-run gives it."""
        problem = dict(ev.get("problem") or {})
        kind = str(problem.get("type", "")).rsplit("/", 1)[-1]
        again: dict[str, Any] | None = problem
        if kind == "cell-busy" and not self.busy():
            again = {"type": "(none)", "detail": "the cell was idle here in the re-run: nothing to refuse"}
        elif kind == "estop" and not self.host.estop_engaged:
            again = {"type": "(none)", "detail": "the e-stop was not engaged here in the re-run"}
        elif ev.get("command") == "insert" and kind not in ("cell-busy", "too-many-jobs"):
            try:
                self.host.precheck_insert((ev.get("params") or {}).get("hole"), idle=not self.busy())
                again = {"type": "(none)", "detail": "the re-run lets this insertion start"}
            except Exception as err:  # the refusal, as the router answers it
                again = problem_for(err)
        self.host.bus.publish({**self.at(i, ev), "problem": again})

    def job(self, ev: dict) -> None:
        if ev.get("job_id") is not None:
            self.jobs[str(ev["job_id"])] = str(ev.get("status"))


def rerun(rec: Recording, folder: Path) -> Rerun:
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
    out = Rerun(recording=None)  # type: ignore[arg-type]
    door = _Door(host, events, out.findings)
    for i, ev in enumerate(events):
        kind = ev.get("type")
        if kind in ("command", "refused") and not _caller_ok(ev.get("caller")):
            out.findings.append((i, f"its caller is not one the server writes: {ev.get('caller')!r}"))
        if kind in ("command_result", "error") and ev.get("command_id") == door.running:
            door.running = None
        elif kind == "job":
            door.job(ev)
        elif kind == "command" and ev.get("command") in ESTOP_COMMANDS:
            door.command(i, ev)
        elif kind == "refused":
            door.refused(i, ev)
        elif kind == "command" and ev.get("command") in COMMANDS:
            span = _span(events, i)
            plan, reason, before_start, at = _stop_plan(span)
            if plan is not None and reason == "e-stop" and not _engaged_by_then(events, i):
                out.findings.append((i + 1 + at, "the command was stopped by an e-stop, but the recording "
                                     "engages none (no `estop` command from its start to the next command)"))
            pacer.arm(plan, reason)
            cancelled = threading.Event()
            if before_start and reason == "cancelled":
                cancelled.set()
            door.t_from, door.running = host.cell.t_s, ev.get("command_id")
            try:
                host.execute(ev["command"], dict(ev.get("params") or {}), ev.get("caller") or {}, ev.get("job_id"),
                             cancelled=cancelled)
            except Exception:  # an error event was published, as in the recording
                pass
    path = recorder.current_path
    recorder.close("verify")
    out.recording = read(path)
    return out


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
    compared: int  # recorded events that matched before the first difference (all of them, if ok)
    recording: Recording
    index: int | None = None  # position of the first differing event in the recording's events
    recorded: dict | None = None
    replayed: dict | None = None
    diffs: list[str] = field(default_factory=list)
    note: str = ""

    @property
    def line(self) -> int | None:
        """The 1-based line of the recording file that holds the differing event (or,
        if every event before it matches, the damaged line)."""
        if self.index is not None:
            return self.index + 2
        return self.recording.damaged_line

    @property
    def chained(self) -> bool:
        return self.recording.chained


def _first_difference(want: list[tuple[int, dict]], got: list[dict], cut: bool) -> Verdict | None:
    """The first recorded event of `want` that the re-run's `got` does not give again
    (None: all of them match); the Verdict's `compared` is filled in by the caller."""
    for j, (i, e) in enumerate(want):
        if j >= len(got):
            return Verdict(False, 0, None, i, e, None, ["the re-run ended before this event"])  # type: ignore[arg-type]
        a, b = _strip(normalize(e)), _strip(normalize(got[j]))
        if _starts_with_reset_command([e]) and i == 0:
            for k in ("t_s", "prev_cell_t_s"):  # the time of the cell before the session, not of this one
                a.pop(k, None)
                b.pop(k, None)
        diffs = differences(a, b)
        if diffs:
            return Verdict(False, 0, None, i, e, got[j], diffs)  # type: ignore[arg-type]
    if len(got) > len(want) and not cut:
        extra = got[len(want)]
        why = (f"the re-run has {len(got) - len(want)} more event(s), from a {extra.get('type')!r} at "
               f"t = {extra.get('t_s')}")
        return Verdict(False, 0, None, None, None, extra, [why])  # type: ignore[arg-type]
    return None


def verify(path: str | Path) -> Verdict:
    """Re-run the recording and compare: the cell's events in order, the door's events
    (e-stops, refusals) in order, each caller's form, and (format 3) the chain of
    every line. The first thing wrong, by its place in the recording, is the verdict."""
    rec = read(path)
    with tempfile.TemporaryDirectory(prefix="workcell-verify-") as tmp:
        again = rerun(rec, Path(tmp))
    got = again.recording.events
    found: list[Verdict] = []
    for kind in (cell_event, server_event):
        v = _first_difference([(i, e) for i, e in enumerate(rec.events) if kind(e)],
                              [e for e in got if kind(e)], rec.cut)
        if v is not None:
            found.append(v)
    found += [Verdict(False, 0, None, i, rec.events[i], None, [why]) for i, why in again.findings]  # type: ignore[arg-type]
    end = len(rec.events)
    if found:
        v = min(found, key=lambda f: end if f.index is None else f.index)
        v.recording = rec
        v.compared = sum(1 for i, e in enumerate(rec.events) if comparable(e) and i < (end if v.index is None
                                                                                        else v.index))
        if rec.damaged_line is not None:
            v.note = f"and line {rec.damaged_line} is damaged: {rec.damage}"
        return v
    n = sum(1 for e in rec.events if comparable(e))
    if rec.damaged_line is not None:  # an audit trail with a damaged line is not to be trusted past it
        return Verdict(False, n, rec, None, None, None,
                       [f"line {rec.damaged_line} is damaged ({rec.damage}): the recording cannot be trusted "
                        f"from there on"], note=f"the {n} events before it match")
    notes = []
    if rec.cut:
        notes.append(f"the recording was cut: compared the {n} events before the cut"
                     if sum(1 for e in got if comparable(e)) > n else "the recording was cut (no end line)")
    if not rec.chained:
        notes.append(f"format {rec.header.get('format_version')}: its lines carry no chain, so an edit that "
                     "keeps the events consistent would not show")
    return Verdict(True, n, rec, note="; ".join(notes))
