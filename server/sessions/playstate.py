"""The state at a playhead, derived from a recording's events alone: where each
module was (the recorded motion profiles, `twin.motion.position_at_event`,
through the viewer's own `view_timeline.Track`), the beams and the sniffer's
reading, what the gripper held, the estimates and results as they were (the
one fold of the stream, `twin.observe.Look`), the event log up to that time.
No viser, no web.

Events are in the order they were emitted, which is not quite time order (a
motion's switches follow it, two modules keep their own clocks), so the state
at t folds every event with `t_s <= t` in time order, as the viewer does.
"""

from __future__ import annotations

import bisect
from typing import Any

import numpy as np

from server.sessions.format import RECORDER_TYPES, Recording, scenario_of
from server.view.timeline import Track, movement_from
from twin.cell import Cell
from twin.model import MODULES
from twin.observe import Look
from twin.truth import true_xy

EPS = 1e-9
LOG_LINES = 40
MARKER_TYPES = frozenset({"command", "estimate", "insertion_result", "insertion", "error", "refused", "estop",
                          "estop_stop", "reset", "calibration", "pick"})
MAX_MARKERS = 2000
#: not in the playhead's log: a job's progress ticks say nothing of the cell
LOG_QUIET = frozenset({"job_progress"})
#: a lane's busy spans closer than this (s) and of one category are drawn as one
LANE_MERGE_S = 0.15


def _f(v: Any, default: float = 0.0) -> float:
    return float(v) if isinstance(v, (int, float)) else default


def describe(ev: dict) -> str:
    """One line of text for an event (the console's log and `workcell replay`)."""
    k = ev.get("type", "?")
    if k == "command":
        params = ", ".join(f"{a}={b}" for a, b in (ev.get("params") or {}).items() if b is not None)
        return f"command {ev.get('command')}({params})"
    if k == "command_result":
        return f"done {ev.get('command')}"
    if k == "error":
        p = ev.get("problem") or {}
        return f"error {ev.get('command')}: {p.get('detail', '')}"
    if k == "motion":
        to = ", ".join(f"{v:.3f}" for v in ev.get("to_mm", []))
        return f"motion {ev.get('module')} -> ({to}) mm in {_f(ev.get('duration_s')):.3f} s [{ev.get('category')}]"
    if k == "switch":
        what = f"beam {ev.get('beam')}" if ev.get("sensor") == "beam" else f"sniffer, hole {ev.get('hole')}"
        return f"switch {what} {ev.get('state')} ({ev.get('tool')})"
    if k == "dwell":
        return f"dwell {ev.get('module')} {ev.get('what')} {_f(ev.get('duration_s')):.2f} s"
    if k == "path":
        return f"path {ev.get('module')} {ev.get('what')} ({len(ev.get('points_mm', []))} points)"
    if k == "estimate":
        what = ev.get("what")
        err = ev.get("error_um")
        if isinstance(err, dict) and "radial" in err:
            return f"estimate {what}{' ' + str(ev['hole']) if what == 'hole' else ''}: {err['radial']:.2f} um off"
        return f"estimate {what}"
    if k == "insertion_result":
        o = ev.get("outcome") or {}
        word = "inserted" if o.get("inserted") else "MISSED"
        return f"insertion into hole {ev.get('hole')}: {word}, {_f(o.get('radial_error_um')):.2f} um radial"
    if k == "insertion":
        return f"peg at hole {ev.get('hole')}: {'in' if ev.get('inserted') else 'missed'}"
    if k == "estop":
        return f"e-stop {'ENGAGED' if ev.get('engaged') else 'released'}"
    if k == "estop_stop":
        return f"{ev.get('module')} stopped by the e-stop"
    if k == "refused":
        return f"refused {ev.get('command')}: {(ev.get('problem') or {}).get('detail', '')}"
    if k == "grasp":
        return f"gripper holds {ev.get('holding')} (believes {ev.get('believed')})"
    if k == "reset":
        return f"reset: scenario {ev.get('scenario')}, seed {ev.get('seed')}"
    if k == "job":
        return f"job {ev.get('job_id')} {ev.get('status')}"
    extra = {a: b for a, b in ev.items() if a not in ("type", "t_s", "seq") and isinstance(b, (str, int, float))}
    return f"{k} " + " ".join(f"{a}={b}" for a, b in list(extra.items())[:4])


def _end_time(ev: dict) -> float:
    t = _f(ev.get("t_s"))
    k = ev.get("type")
    if k in ("motion", "dwell"):
        return t + _f(ev.get("duration_s"))
    if k == "path" and ev.get("times_s"):
        return _f(ev["times_s"][-1], t)
    return t


class Timeline:
    """A recording as a function of simulated time."""

    def __init__(self, rec: Recording):
        self.rec = rec
        self.events = [e for e in rec.events if isinstance(e, dict)]
        self.times = [_f(e.get("t_s")) for e in self.events]
        # what came before the cell's `reset` (the command that made it) is at its start: a
        # recording of before 0.2 stamped it with the previous cell's clock
        first = next((i for i, e in enumerate(self.events) if e.get("type") == "reset"), None)
        if first is not None:
            for i in range(first):
                self.times[i] = min(self.times[i], self.times[first])
        n = len(self.events)
        # feeding a view in file order: event i is due once the playhead reaches the
        # least time of it and everything after it (so no event is fed late)
        keys = [0.0] * n
        low = float("inf")
        for i in range(n - 1, -1, -1):
            low = min(low, self.times[i])
            keys[i] = low
        self.keys = keys
        self.order = sorted(range(n), key=lambda i: (self.times[i], i))
        self.sorted_times = [self.times[i] for i in self.order]
        # when each event's motion (or dwell) ends on the playback clock; one an e-stop cut
        # (an `estop_stop` of its module after it) ends at the stop, not where it was planned to
        self.ends = [t + _end_time(e) - _f(e.get("t_s")) for t, e in zip(self.times, self.events)]
        running: dict[str, int] = {}  # each module's last motion or dwell so far
        for i, e in enumerate(self.events):
            if e.get("type") in ("motion", "dwell", "path"):
                running[e.get("module")] = i
            elif e.get("type") == "estop_stop" and e.get("module") in running:
                j = running[e.get("module")]
                self.ends[j] = max(self.times[j], min(self.ends[j], self.times[i]))
        self.duration_s = max([0.0] + self.ends)
        self.cell = Cell(scenario_of(rec.header), rec.seed)  # the recorded start: home poses, the hidden truth
        snap = self.cell.snapshot()
        self.home = {m: np.array([snap["modules"][m]["reported_mm"][k] for k in "xyz"]) for m in MODULES}
        self.start = snap
        self.tracks = {m: Track(self.home[m].copy()) for m in MODULES}
        for ev in self.events:
            mod = ev.get("module")
            if mod not in self.tracks:
                continue
            if ev.get("type") in ("motion", "path", "dwell"):
                mv = movement_from(ev, self.tracks[mod].last_position())
                if mv is not None:
                    self.tracks[mod].add(mv)
            elif ev.get("type") == "estop_stop":
                self.tracks[mod].stop(_f(ev.get("t_s")), ev.get("at_mm"))

    # ---- navigation ------------------------------------------------------------------------------
    def clamp(self, t: float) -> float:
        return min(max(float(t), 0.0), self.duration_s)

    def next_time(self, t: float) -> float | None:
        """The first event time after t."""
        i = bisect.bisect_right(self.sorted_times, t + EPS)
        return self.sorted_times[i] if i < len(self.sorted_times) else None

    def prev_time(self, t: float) -> float | None:
        i = bisect.bisect_left(self.sorted_times, t - EPS)
        return self.sorted_times[i - 1] if i > 0 else None

    def happened(self, t: float) -> list[int]:
        """Indices of the events with t_s <= t, in time order."""
        return self.order[:bisect.bisect_right(self.sorted_times, t + EPS)]

    def markers(self) -> list[dict]:
        out = []
        for i, ev in enumerate(self.events):
            if ev.get("type") in MARKER_TYPES:
                out.append({"index": i, "t_s": self.times[i], "type": ev.get("type"), "label": describe(ev)})
        if len(out) > MAX_MARKERS:  # keep the important ones, then thin the rest
            key = [m for m in out if m["type"] in ("command", "error", "insertion_result", "estop")]
            rest = [m for m in out if m not in key]
            step = max(1, len(rest) // max(1, MAX_MARKERS - len(key)))
            out = sorted(key + rest[::step], key=lambda m: m["index"])[:MAX_MARKERS]
        return out

    def lanes(self) -> dict[str, list[list]]:
        """Each module's busy spans, [t0, t1, category], in time order: its motions,
        paths and dwells (what the timeline draws as one lane per module)."""
        out: dict[str, list[list]] = {m: [] for m in MODULES}
        for t, t1, ev in zip(self.times, self.ends, self.events):
            mod = ev.get("module")
            if ev.get("type") not in ("motion", "path", "dwell") or mod not in out:
                continue
            cat = str(ev.get("category") or ev.get("type"))
            spans = out[mod]
            if spans and spans[-1][2] == cat and t - spans[-1][1] <= LANE_MERGE_S:
                spans[-1][1] = max(spans[-1][1], t1)
            else:
                spans.append([t, t1, cat])
        return {m: [[round(a, 4), round(b, 4), c] for a, b, c in spans] for m, spans in out.items()}

    # ---- the state at t ----------------------------------------------------------------------------------
    def module_pose(self, module: str, t: float) -> dict:
        r = self.tracks[module].at(t)
        p = true_xy(self.cell.truth, MODULES.index(module), np.asarray(r[:2], dtype=float)[None, None])[0, 0]
        return {"reported_mm": [round(float(v), 6) for v in r],
                "true_mm": [round(float(p[0]), 6), round(float(p[1]), 6), round(float(r[2]), 6)],
                "moving": self.tracks[module].moving(t)}

    def state_at(self, t: float, log_lines: int = LOG_LINES) -> dict[str, Any]:
        t = self.clamp(t)
        look = Look.from_snapshot(self.start)  # the one fold of the stream (`twin.observe`)
        errors: list[dict] = []
        open_cmd: dict | None = None
        done = self.happened(t)
        for i in done:
            ev = self.events[i]
            look.apply(ev)
            k = ev.get("type")
            if k == "error":
                errors.append({"t_s": self.times[i], "command": ev.get("command"),
                               "detail": (ev.get("problem") or {}).get("detail")})
                if open_cmd and ev.get("command_id") == open_cmd.get("command_id"):
                    open_cmd = None
            elif k == "command":
                open_cmd = {"command": ev.get("command"), "params": ev.get("params"), "t_s": self.times[i],
                            "command_id": ev.get("command_id")}
            elif k == "command_result" and open_cmd and ev.get("command_id") == open_cmd.get("command_id"):
                open_cmd = None
        m = self.cell.model
        z_sniffer = float(self.tracks[MODULES[m.sniffer_module]].at(t)[2])
        insertions = look.insertions
        log = [{"index": i, "t_s": self.times[i], "type": self.events[i].get("type"),
                "text": describe(self.events[i])}
               for i in [j for j in sorted(done) if self.events[j].get("type") not in RECORDER_TYPES | LOG_QUIET]
               [-log_lines:]]
        return {"t_s": round(t, 6), "duration_s": round(self.duration_s, 6), "events_done": len(done),
                "event_count": len(self.events),
                "modules": {m: self.module_pose(m, t) for m in MODULES},
                "beams": look.beams(),
                "sniffer_reading": look.sniffer_reading(m, z_sniffer),
                "holding": look.holding, "pegs_left": look.pegs_left,
                "estop_engaged": look.estop, "filled_holes": sorted(look.filled), "command": open_cmd,
                "estimates": look.estimates, "insertions": insertions,
                "last_insertion": insertions[-1] if insertions else None,
                "errors": errors[-10:], "error_count": len(errors), "log": log,
                "next_event_t_s": self.next_time(t), "prev_event_t_s": self.prev_time(t)}

