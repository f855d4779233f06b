"""Recorded sessions: the file format, a reader that survives a cut, summaries.

A recording is JSON Lines, one JSON object per line, UTF-8:

    {"format": "workcell-twin-recording", "format_version": 3, "twin_version": ..., "id": ...,
     "started_at": ..., "scenario": {"name", "title", "data"}, "seed": ..., "chain": ...}  <- the header
    {"type": "command", "t_s": 0.0, "seq": 1, ..., "chain": ...}                   <- events, as they happened
    ...
    {"type": "recording_end", "t_s": ..., "reason": "reset", "events": N, ..., "chain": ...}  <- a clean close

The header carries the whole scenario (every parameter, defaults filled in) so
that the session can be re-created without the scenario file. Events are the
dicts of the cell's event stream (each with `type` and `t_s`), with every float
rounded to `ROUND_SIG` significant digits (`normalize`), the same rounding
that a verification applies to a re-run before comparing (the kinds are
declared in `twin.events`). The recorder adds only `recording_end`.

The chain (format 3): every line's `chain` is the hex SHA-256 of the line
before's chain and this line's content without its `chain` (`canonical`: the
JSON with sorted keys, no spaces); the header's "line before" is `chain_seed`,
a hash of the format, the session's id and its start, so that a line cannot
move between recordings either. `read` checks it line by line: the first line
whose chain does not follow (a line edited, inserted, deleted or moved there)
is `damaged_line`, as an unreadable one is, and reading stops there. What the
chain does not stop: someone who rewrites the file and computes the chain
again, and a cut at a line boundary with the end line gone (a `kill -9` leaves
the same); see the README.

Formats 2 and 1 carry no chain and are still read (`chained` is False).
Format 1 (before `grasp` events) is upgraded as it loads (`upgrade`): a
switch's "beam:M" becomes sensor "beam", beam "M", and the recorder's `truth`
lines and the gripper's dwell labels become `grasp` events.

A writer flushes every line. A process killed mid-write (`kill -9`) leaves
at most one partial last line: `read` returns every whole line before it and
says the recording was cut (`truncated`; a recording without its end line is
`cut` as well). Nothing here imports a web framework.
"""

from __future__ import annotations

import hashlib
import json
import math
import secrets
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from server.hosting.jsonable import jsonable
from twin import __version__
from twin.errors import TwinError
from twin.folders import NAME, NamedFiles
from twin.scenario import Scenario, validate

FORMAT = "workcell-twin-recording"
FORMAT_VERSION = 3  # 3: every line chained (`chain`); 2: typed switch fields (sensor, beam), `grasp` events
#: the first format whose lines carry a chain
CHAINED_FROM = 3
CHAIN = "chain"
SUFFIX = ".jsonl"
#: floats are written with this many significant digits (1e-9 mm at a metre, 1e-9 s at 1000 s)
ROUND_SIG = 12
END = "recording_end"
TRUTH = "truth"
#: types the recorder writes itself (not from the event stream)
RECORDER_TYPES = frozenset({END, TRUTH})
ID_RE = NAME


class RecordingError(TwinError):
    """A file that is not a readable recording (no header, another format, ...)."""

    kind = "invalid-recording"


# ---- values --------------------------------------------------------------------------------------
def normalize(obj: Any) -> Any:
    """Plain JSON values with floats rounded to ROUND_SIG digits (numpy scalars and
    arrays become numbers and lists; NaN and infinity become null)."""
    return jsonable(obj, ROUND_SIG)


def dumps(obj: Any) -> str:
    """One line of a recording (no newline)."""
    return json.dumps(normalize(obj), separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def canonical(obj: dict) -> str:
    """What a line's chain covers: its content (without `chain`) as JSON, keys sorted."""
    body = {k: v for k, v in obj.items() if k != CHAIN}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def chain_seed(header: dict) -> str:
    """The chain's start: the format and the session's id and start, so that a line
    chained in one recording does not follow in another."""
    start = f"{FORMAT}\n{header.get('id')}\n{header.get('started_at')}"
    return hashlib.sha256(start.encode()).hexdigest()


def link(prev: str, obj: dict) -> str:
    """A line's chain: SHA-256 over the line before's chain and this line's content."""
    return hashlib.sha256((prev + "\n" + canonical(obj)).encode()).hexdigest()


def chained(objs: list[dict]) -> list[str]:
    """Whole lines (with newlines) of a recording, header first, chained anew (the
    golden recordings' fixed stamps are written through this)."""
    out, prev = [], ""
    for n, obj in enumerate(objs):
        body = normalize({k: v for k, v in obj.items() if k != CHAIN})
        prev = link(chain_seed(body) if n == 0 else prev, body)
        out.append(dumps({**body, CHAIN: prev}) + "\n")
    return out


def new_id(now: datetime | None = None) -> str:
    now = now or datetime.now(UTC)
    return f"{now:%Y%m%d-%H%M%S}.{now.microsecond // 1000:03d}-{secrets.token_hex(3)}"


def iso(now: datetime | None = None) -> str:
    return (now or datetime.now(UTC)).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def make_header(scenario: Scenario, seed: int, name: str, rec_id: str, started_at: str | None = None) -> dict:
    """The first line: format, versions, the whole scenario and the seed."""
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "twin_version": __version__, "id": rec_id,
            "started_at": started_at or iso(),
            "scenario": {"name": name, "title": scenario.scenario.name, "data": scenario.model_dump(mode="json")},
            "seed": int(seed)}


def scenario_of(header: dict) -> Scenario:
    """The recorded scenario, validated again."""
    try:
        return validate(header["scenario"]["data"], source="the recording's scenario")
    except (KeyError, TypeError):
        raise RecordingError("the recording's header has no scenario data") from None


# ---- writing ---------------------------------------------------------------------------------------
class RecordingWriter:
    """Appends lines to a new recording, one write and one flush per line."""

    def __init__(self, path: Path, header: dict):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "x", encoding="utf-8", newline="\n")  # never overwrite a recording
        self._lock = threading.Lock()
        self.events = 0
        self.last_t_s = 0.0
        self.header = normalize(header)
        self._chain = chain_seed(self.header)
        self._line(self.header)

    def _line(self, obj: dict) -> None:
        body = normalize(obj)
        chain = link(self._chain, body)
        self._f.write(dumps({**body, CHAIN: chain}) + "\n")
        self._f.flush()
        self._chain = chain

    def append(self, event: dict) -> None:
        with self._lock:
            if self._f.closed:
                return
            self._line(event)
            self.events += 1
            t = event.get("t_s")
            if isinstance(t, (int, float)) and math.isfinite(t):
                self.last_t_s = max(self.last_t_s, float(t))

    def close(self, reason: str = "closed", end: bool = True) -> None:
        """Write the end line and close (`end=False`: close as a crash would leave it, for tests)."""
        with self._lock:
            if self._f.closed:
                return
            if end:
                self._line({"type": END, "t_s": self.last_t_s, "reason": reason, "events": self.events,
                            "ended_at": iso()})
            self._f.close()

    @property
    def closed(self) -> bool:
        return self._f.closed


# ---- reading ---------------------------------------------------------------------------------------
@dataclass
class Recording:
    path: Path
    header: dict
    events: list[dict] = field(default_factory=list)
    end: dict | None = None  # the end line, if the recording was closed cleanly
    truncated: bool = False  # the last line was incomplete (and is left out)
    damaged_line: int | None = None  # 1-based number of the first line unreadable or off the chain (read up to it)
    damage: str | None = None  # what is wrong with that line, in words
    size_bytes: int = 0

    @property
    def chained(self) -> bool:
        """Its lines carry a chain (format 3 on): an edit, an insertion or a deletion shows."""
        v = self.header.get("format_version")
        return isinstance(v, int) and v >= CHAINED_FROM

    @property
    def id(self) -> str:
        """The session's id: its file's stem (the header's `id` is the one it was recorded as)."""
        return self.path.stem

    @property
    def cut(self) -> bool:
        """The recording stops short: a partial last line, a damaged line, or no end line."""
        return self.truncated or self.damaged_line is not None or self.end is None

    @property
    def seed(self) -> int:
        return int(self.header["seed"])

    @property
    def scenario_name(self) -> str:
        return str(self.header["scenario"]["name"])

    @property
    def duration_s(self) -> float:
        ts = [e["t_s"] for e in self.events if isinstance(e.get("t_s"), (int, float))]
        return float(max(ts)) if ts else 0.0


def whole_lines(path: Path) -> Iterator[bytes]:
    """Every complete line (with its newline) of a file, never a partial last one."""
    with open(path, "rb") as f:
        for line in f:
            if line.endswith(b"\n"):
                yield line


def _check_header(header: Any, path: Path) -> dict:
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise RecordingError(f"{path.name!r} is not a workcell recording (no header line)")
    v = header.get("format_version")
    if not isinstance(v, int) or v > FORMAT_VERSION:
        raise RecordingError(f"{path.name!r} has format version {v!r}; this twin reads up to {FORMAT_VERSION}")
    for key in ("scenario", "seed"):
        if key not in header:
            raise RecordingError(f"{path.name!r}: the header has no {key!r}")
    return header


#: format 1's dwell labels that changed what the gripper held
_V1_HOLD = {"take calibration pin": "pin", "grasp peg": "peg", "put back calibration pin": "none",
            "release into bin": "none", "release peg": "none"}


def upgrade(events: list[dict], header: dict) -> list[dict]:
    """Format 1 events as format 2 has them (see the module's docstring)."""
    try:
        pegs = int(header["scenario"]["data"]["bin"]["pegs"])
    except (KeyError, TypeError, ValueError):
        pegs = 0
    holding, grasp = "none", [0.0, 0.0]
    out: list[dict] = []

    def grasp_at(t: float) -> None:
        out.append({"type": "grasp", "t_s": t, "holding": holding, "believed": holding, "grasp_mm": list(grasp),
                    "pegs_left": pegs})

    for ev in events:
        k = ev.get("type")
        if k == TRUTH:
            grasp = [float(v) for v in ev.get("grasp_mm", grasp)]
            grasp_at(float(ev.get("t_s", 0.0)))
            continue
        if k == "switch" and str(ev.get("sensor", "")).startswith("beam:"):
            ev = {**ev, "sensor": "beam", "beam": ev["sensor"].split(":", 1)[1]}
        out.append(ev)
        if k == "dwell" and ev.get("what") in _V1_HOLD:
            new = _V1_HOLD[ev["what"]]
            if ev["what"] == "release into bin" and holding == "peg":
                pegs += 1
            holding = new
            grasp_at(float(ev.get("t_s", 0.0)) + float(ev.get("duration_s", 0.0)))
        elif k == "pick":
            pegs = int(ev.get("pegs_left", pegs))
            grasp_at(float(ev.get("t_s", 0.0)))
    return out


def read(path: str | Path) -> Recording:
    """A recording, up to its last whole line; says whether it was cut."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise RecordingError(f"no recording {path.name!r}") from None
    except (IsADirectoryError, PermissionError) as err:
        raise RecordingError(f"cannot read recording {path.name!r}: {err.strerror or err}") from None
    lines = data.split(b"\n")
    truncated = lines[-1] != b""  # the file does not end with a newline
    lines = lines[:-1]
    if not lines:
        raise RecordingError(f"{path.name!r} is empty or has no whole header line")
    try:
        header = _check_header(json.loads(lines[0]), path)
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise RecordingError(f"{path.name!r} is not a workcell recording (its first line is not JSON)") from None
    rec = Recording(path, header, truncated=truncated, size_bytes=len(data))
    prev = chain_seed(header) if rec.chained else None
    if prev is not None:
        prev = _follows(rec, 1, header, prev)
    for n, raw in enumerate(lines[1:], start=2):
        if rec.damaged_line is not None:
            break
        try:
            obj = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            obj = None
        if not isinstance(obj, dict) or "type" not in obj:
            rec.damaged_line, rec.damage = n, "not a JSON event"
            break
        if prev is not None:
            prev = _follows(rec, n, obj, prev)
            if prev is None:
                break
        if obj["type"] == END:
            rec.end = obj
            if prev is not None and n < len(lines):  # (format 2 and 1: what follows the end is not read)
                rec.damaged_line, rec.damage = n + 1, "a line after the recording's end line"
            break
        rec.events.append(obj)
    if header.get("format_version") == 1:
        rec.events = upgrade(rec.events, header)
    return rec


def _follows(rec: Recording, n: int, obj: dict, prev: str) -> str | None:
    """Line n's chain if it follows from `prev` (taken out of `obj`), else None, the
    line marked as damaged."""
    got = obj.pop(CHAIN, None)
    want = link(prev, obj)
    if got == want:
        return want
    rec.damaged_line = n
    rec.damage = ("it has no chain" if got is None else
                  "its chain does not follow from the line before (a line edited, inserted, deleted or moved)")
    return None


def summary(rec: Recording) -> dict[str, Any]:
    """What a listing shows of one recording."""
    h = rec.header
    types = [e.get("type") for e in rec.events]
    return {"id": rec.id, "started_at": h.get("started_at"), "scenario": rec.scenario_name,
            "scenario_title": h["scenario"].get("title"), "seed": rec.seed,
            "duration_s": round(rec.duration_s, 6), "event_count": len(rec.events),
            "commands": sum(1 for e in rec.events if e.get("type") == "command"),
            "insertions": types.count("insertion_result"), "errors": types.count("error"),
            "cut": rec.cut, "truncated": rec.truncated, "ended": rec.end is not None,
            "damaged_line": rec.damaged_line, "chained": rec.chained,
            "end_reason": rec.end.get("reason") if rec.end else None,
            "format_version": h.get("format_version"), "twin_version": h.get("twin_version"),
            "size_bytes": rec.size_bytes}


# ---- a folder of recordings ------------------------------------------------------------------------
class SessionStore(NamedFiles):
    """The recordings of one folder, by id (the file's stem)."""

    def __init__(self, folder: str | Path):
        super().__init__(folder, SUFFIX, "session", listed=20)

    def ids(self) -> list[str]:
        return self.names()

    def read(self, rec_id: str) -> Recording:
        return read(self.path(rec_id))

    def delete(self, rec_id: str) -> None:
        self.path(rec_id).unlink()
