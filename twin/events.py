"""The one stream of events: every kind the cell emits, declared as a small
frozen dataclass with its units in its field names, and serialised in one
place (`to_dict`). The executor and the strategy emit these objects to a sink;
the interactive cell turns each into its dict once, and the server's event
bus, the viewer, the recorder and the fold of the stream (`twin.observe`)
consume those dicts. Consumers read fields; nothing here is a sentence to
parse. Events are only built for a batch of one (the interactive cell): a
campaign passes no sink and pays nothing.

Every event has `type` (the class's `TYPE`) and `t_s` (simulated time, s).
Positions are mm, errors um, angles deg.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, Protocol

import numpy as np

Event = dict[str, Any]
Sink = Callable[["CellEvent"], None]  # the executor's: typed events
Listener = Callable[[Event], None]  # the interactive cell's listeners: the same events, serialised
Holding = Literal["none", "peg", "pin"]


class Pacer(Protocol):
    """Paces simulated time against the wall clock for a watching operator.
    `until(t_s)` returns once simulated time t_s has been shown, or raises
    `Interrupted` with the simulated time at which an e-stop landed."""

    def until(self, t_s: float) -> None: ...


class Interrupted(Exception):
    def __init__(self, t_s: float):
        super().__init__(f"interrupted at t = {t_s:.3f} s")
        self.t_s = t_s


def mm(v) -> list[float]:
    return [round(float(x), 6) for x in np.ravel(v)]


def um(v) -> float | list[float]:
    a = np.asarray(v, dtype=float) * 1e3
    return round(float(a), 4) if a.ndim == 0 else [round(float(x), 4) for x in a.ravel()]


def scalar(v) -> float:
    return float(np.ravel(v)[0])


# ---- the kinds ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class CellEvent:
    TYPE: ClassVar[str] = ""
    t_s: float


@dataclass(frozen=True)
class Reset(CellEvent):
    """A fresh cell: new hidden truth from `seed`, modules at home."""

    TYPE: ClassVar[str] = "reset"
    scenario: str
    seed: int


@dataclass(frozen=True)
class Motion(CellEvent):
    """A straight segment with a trapezoidal profile (reported coordinates)."""

    TYPE: ClassVar[str] = "motion"
    module: str
    from_mm: list[float]
    to_mm: list[float]
    planned_to_mm: list[float]
    duration_s: float
    v0_mm_s: float
    v1_mm_s: float
    vmax_mm_s: float
    accel_mm_s2: float
    category: str


@dataclass(frozen=True)
class Turn(CellEvent):
    """The gripper's theta axis turning (reported angles, deg) with a trapezoidal profile."""

    TYPE: ClassVar[str] = "turn"
    module: str
    from_deg: float
    to_deg: float
    duration_s: float
    category: str


@dataclass(frozen=True)
class Path(CellEvent):
    """A polyline at search speed (the spiral): its vertices and when each is reached."""

    TYPE: ClassVar[str] = "path"
    module: str
    what: str
    points_mm: list[list[float]]
    times_s: list[float]


@dataclass(frozen=True)
class Switch(CellEvent):
    """A sensor switched at t_s; the controller latched the module's reported
    position `latched_mm` at `latched_t_s` (the latency later). `sensor` is
    "beam" (with `beam` M, N or P; state "broken" or "made") or "sniffer"
    (with `hole`; state "hole" or "surface")."""

    TYPE: ClassVar[str] = "switch"
    module: str
    sensor: Literal["beam", "sniffer"]
    state: Literal["broken", "made", "hole", "surface"]
    tool: str
    latched_t_s: float
    latched_mm: list[float]
    beam: str | None = None
    hole: int | None = None


@dataclass(frozen=True)
class Dwell(CellEvent):
    """A module standing still for `duration_s` (the fingers closing, opening); `what` is its label."""

    TYPE: ClassVar[str] = "dwell"
    module: str
    what: str
    duration_s: float


@dataclass(frozen=True)
class Wait(CellEvent):
    """A module waiting for the other one (booked as `wait` in the cycle's split)."""

    TYPE: ClassVar[str] = "wait"
    module: str
    duration_s: float


@dataclass(frozen=True)
class EstopStop(CellEvent):
    """The e-stop landed: `module` stopped at `at_mm`."""

    TYPE: ClassVar[str] = "estop_stop"
    module: str
    at_mm: list[float]


@dataclass(frozen=True)
class Grasp(CellEvent):
    """What the gripper's fingers now hold, where a grasp changes (pick, put back,
    release in a hole, the pin, a slip). `holding` and `grasp_mm` (the held
    part's axis from the gripper's, mm) are the truth; `believed` is what the
    controller thinks it holds."""

    TYPE: ClassVar[str] = "grasp"
    holding: Holding
    believed: Holding
    grasp_mm: list[float]
    pegs_left: int
    part_deg: float | None = None  # a prism's true orientation on the work surface, deg (None: round)


@dataclass(frozen=True)
class Pick(CellEvent):
    """The fingers closed at the pick point; `aimed` says how the gripper knew where
    ("cross-beam": C and the guess; "drawing"); `captured` is the truth."""

    TYPE: ClassVar[str] = "pick"
    pegs_left: int
    aimed: str
    captured: bool


@dataclass(frozen=True)
class Insertion(CellEvent):
    """The outcome rule at the moment the peg reached the hole (the truth)."""

    TYPE: ClassVar[str] = "insertion"
    hole: int
    inserted: bool
    radial_error_um: float
    margin_um: float
    miss_um: list[float]


@dataclass(frozen=True)
class Fault(CellEvent):
    """An injected fault happened (`what`), with its size in `mrad` or `um`."""

    TYPE: ClassVar[str] = "fault"
    what: str
    mrad: float | None = None
    um: float | None = None


@dataclass(frozen=True)
class Check(CellEvent):
    """The strategy noticed something (beyond the paper): a fit's residual above the
    sensors' noise, a lost reading, a re-pass that disagrees with the first pass, a
    predicted miss probability above its threshold; `action` says what it did."""

    TYPE: ClassVar[str] = "check"
    what: str
    action: str
    value: float | None = None


@dataclass(frozen=True)
class Calibration(CellEvent):
    """The beam calibration ended (its report follows as an `estimate`)."""

    TYPE: ClassVar[str] = "calibration"
    module: str
    points: int


@dataclass(frozen=True)
class Estimate(CellEvent):
    """A localization report (`what`: calibration, sniffer, hole or peg): the
    estimate beside the truth, with the error in um; `report` is flattened
    into the event."""

    TYPE: ClassVar[str] = "estimate"
    what: str
    report: dict = field(default_factory=dict)


@dataclass(frozen=True)
class InsertionResult(CellEvent):
    """A whole cycle's report (outcome, target beside its truth, estimates, time split), flattened."""

    TYPE: ClassVar[str] = "insertion_result"
    report: dict = field(default_factory=dict)


KINDS: dict[str, type[CellEvent]] = {k.TYPE: k for k in (
    Reset, Motion, Turn, Path, Switch, Dwell, Wait, EstopStop, Grasp, Pick, Insertion, Fault, Check, Calibration,
    Estimate,
    InsertionResult)}
_FLAT = ("report",)  # fields whose contents are the event's own keys on the wire


def to_dict(ev: CellEvent) -> Event:
    """The event as it goes on the wire and into recordings: `type`, `t_s`, then its
    fields (a field that is None is left out; a report is flattened)."""
    out: Event = {"type": ev.TYPE, "t_s": float(ev.t_s)}
    for f in dataclasses.fields(ev):
        if f.name == "t_s":
            continue
        v = getattr(ev, f.name)
        if f.name in _FLAT:
            out.update({k: val for k, val in v.items() if k not in ("type", "t_s")})
        elif v is not None:
            out[f.name] = v
    return out


def from_dict(d: Event) -> CellEvent | None:
    """The typed event of a wire dict (None for a kind the cell does not emit, e.g.
    the server's `command`). Unknown keys of a flattened kind go to its report."""
    kind = KINDS.get(d.get("type"))  # type: ignore[arg-type]
    if kind is None:
        return None
    names = {f.name for f in dataclasses.fields(kind)}
    args = {k: v for k, v in d.items() if k in names and k not in _FLAT}
    if "report" in names:
        args["report"] = {k: v for k, v in d.items() if k not in names and k not in ("type", "seq")}
    return kind(**args)
