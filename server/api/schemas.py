"""Request and response bodies of the API, apart from the twin's own objects.

Requests are strict: unknown fields, wrong types, NaN or infinity, and absurd
magnitudes are refused (422) before anything reaches the cell. Units are in the
field names: positions mm, errors um, times s, angles deg."""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator, model_validator


def _integral(v: Any) -> Any:
    return int(v) if isinstance(v, float) and v.is_integer() else v


#: with an int's limits: 29.0 is an integer (as JSON Schema's "integer", a number without a fraction); 29.5 and
#: true are not
INTEGRAL = BeforeValidator(_integral)
Step = Annotated[float, Field(ge=-2000, le=2000, allow_inf_nan=False)]
Coord = Annotated[float, Field(ge=-5000, le=5000, allow_inf_nan=False)]
Angle = Annotated[float, Field(ge=-360, le=360, allow_inf_nan=False)]
Speed = Annotated[float, Field(ge=0.01, le=10_000, allow_inf_nan=False)]  # (twin.jog.MIN_JOG_SPEED_MM_S)
Seed = Annotated[int, Field(ge=0, lt=2**63), INTEGRAL]  # (lt: OpenAPI's bounds are floats, 2**63 one exactly)
Hole = Annotated[int, Field(ge=0, le=9999, description="hole index, 0-based"), INTEGRAL]
Name = Annotated[str, Field(min_length=1, max_length=128)]
SET_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*){0,7}")


class Request(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class Open(BaseModel):
    model_config = ConfigDict(extra="allow")


# ---- requests --------------------------------------------------------------------
class ResetRequest(Request):
    model_config = ConfigDict(json_schema_extra={"examples": [{"scenario": "paper-1993", "seed": 7}, {}]})
    scenario: Name | None = Field(None, description="a name from GET /api/scenarios (default: the current one)")
    seed: Seed | None = Field(None, description="the hidden truth's seed (default: the current one)")


class RecoverRequest(Request):
    """What POST /api/cell/recover does besides raising the tools and putting a held part back."""

    model_config = ConfigDict(json_schema_extra={"examples": [{}, {"home": True}]})
    home: bool = Field(False, description="also send both modules home")


#: a jog's kinds: a step, a target, a turn, a turn to
JOG_KINDS = (("dx_mm", "dy_mm", "dz_mm"), ("x_mm", "y_mm", "z_mm"), ("dtheta_deg",), ("theta_deg",))


def one_kind_rule() -> dict[str, Any]:
    """The one-kind rule as a schema of what it refuses (for a `not`, which generated clients leave
    alone): no kind given (each field left out or null), or fields of two kinds given."""
    def some(keys: tuple[str, ...]) -> dict[str, Any]:
        return {"anyOf": [{"required": [k], "properties": {k: {"type": "number"}}} for k in keys]}
    return {"anyOf": [{"properties": {k: {"type": "null"} for ks in JOG_KINDS for k in ks}},
                      *({"allOf": [some(a), some(b)]} for i, a in enumerate(JOG_KINDS) for b in JOG_KINDS[i + 1:])]}


def _one_kind_schema(schema: dict[str, Any]) -> None:
    schema["examples"] = [{"dx_mm": 10.0}, {"x_mm": 400.0, "y_mm": 600.0}, {"dz_mm": -20.0, "speed_mm_s": 20.0},
                          {"dtheta_deg": 5.0}]
    schema["not"] = one_kind_rule()


#: an operation's `openapi_extra` key: its query's parameters depend on each other by this rule (a schema for
#: a `not`), and the document writes them as one object (server.app._query_objects)
QUERY_RULE = "x-query-rule"


class JogRequest(Request):
    """A relative step (dx_mm, dy_mm, dz_mm) or an absolute target (x_mm, y_mm, z_mm;
    an axis left out stays where it is), never both. A move in both xy and z rises
    first, or descends last. Or, for the gripper, a turn of its theta axis (a
    prismatic part turns with it): dtheta_deg, or theta_deg, alone."""

    model_config = ConfigDict(json_schema_extra=_one_kind_schema)
    dx_mm: Step | None = None
    dy_mm: Step | None = None
    dz_mm: Step | None = None
    x_mm: Coord | None = None
    y_mm: Coord | None = None
    z_mm: Coord | None = None
    speed_mm_s: Speed | None = Field(None, description="at most the scenario's axis speed limit")
    dtheta_deg: Angle | None = Field(None, description="the gripper only: turn its theta axis by this (reported)")
    theta_deg: Angle | None = Field(None, description="the gripper only: turn its theta axis to this (reported)")

    @model_validator(mode="after")
    def _one_kind(self) -> JogRequest:
        rel = any(v is not None for v in (self.dx_mm, self.dy_mm, self.dz_mm))
        ab = any(v is not None for v in (self.x_mm, self.y_mm, self.z_mm))
        turning = self.dtheta_deg is not None or self.theta_deg is not None
        if turning:
            if rel or ab or (self.dtheta_deg is not None and self.theta_deg is not None):
                raise ValueError("a turn is dtheta_deg or theta_deg alone: no xy or z move with it")
            return self
        if rel == ab:
            raise ValueError("give a relative step (dx_mm, dy_mm, dz_mm) or an absolute target "
                             "(x_mm, y_mm, z_mm), not both and not neither")
        return self

    def params(self, module: str) -> dict[str, Any]:
        if self.dtheta_deg is not None or self.theta_deg is not None:
            return {"module": module, "delta_mm": None, "target_mm": None, "speed_mm_s": None,
                    "dtheta_deg": self.dtheta_deg, "theta_deg": self.theta_deg}
        if any(v is not None for v in (self.dx_mm, self.dy_mm, self.dz_mm)):
            delta = [v or 0.0 for v in (self.dx_mm, self.dy_mm, self.dz_mm)]
            return {"module": module, "delta_mm": delta, "target_mm": None, "speed_mm_s": self.speed_mm_s}
        return {"module": module, "delta_mm": None, "target_mm": [self.x_mm, self.y_mm, self.z_mm],
                "speed_mm_s": self.speed_mm_s}


class CalibrationRequest(Request):
    model_config = ConfigDict(json_schema_extra={"examples": [{"module": "gripper", "points_per_beam": 4}]})
    module: Name = Field("gripper", description="the module that crosses the beams (gripper: with the pin)")
    points_per_beam: Annotated[int, Field(ge=2, le=50), INTEGRAL] | None = Field(
        None, description="crossings per beam (default: the scenario's)")


class HoleRequest(Request):
    model_config = ConfigDict(json_schema_extra={"examples": [{"hole": 1}, {"hole": 0, "guess_mm": [372.0, 1052.0]}]})
    hole: Hole
    guess_mm: Annotated[list[Coord], Field(min_length=2, max_length=2)] | None = Field(
        None, description="[x, y] where to start looking (default: the drawing's position)")


class InsertionRequest(Request):
    model_config = ConfigDict(json_schema_extra={"examples": [{"hole": 1}]})
    hole: Hole
    peg: Literal["bin"] = Field("bin", description="where the peg comes from: a fresh one from the parts bin "
                                                   "(a part already held must be put back first)")


def _set_value_refused(depth: int) -> dict[str, Any]:
    """What `_check_value` refuses at `depth`, as a schema (for a `not`, which generated clients leave
    alone): an object, a number beyond 1e12, a string longer than 1,000 characters, a list of more than 100
    items or nested more than 3 deep."""
    deeper = _set_value_refused(depth + 1) if depth < 3 else {}
    return {"anyOf": [{"type": "object"}, {"type": "number", "not": {"minimum": -1e12, "maximum": 1e12}},
                      {"type": "string", "minLength": 1001}, {"type": "array", "minItems": 101},
                      {"type": "array", "contains": deeper}]}


class CampaignRequest(Request):
    model_config = ConfigDict(json_schema_extra={"examples": [
        {"scenario": "paper-1993", "trials": 200, "seed": 1993, "set": {"hole.clearance_um": 30}}]})
    scenario: Name
    trials: Annotated[int, Field(ge=1, le=1_000_000), INTEGRAL] | None = Field(
        None, description="trials per row (default: the scenario's campaign.trials)")
    seed: Seed | None = Field(None, description="default: the scenario's campaign.seed")
    # ((?!\n): a Python `$`, as jsonschema's and hypothesis', also matches before a last newline)
    set: dict[str, Any] = Field(default_factory=dict, max_length=64,
                                description="dotted parameter path -> value, as `workcell run --set`",
                                json_schema_extra={"propertyNames": {"pattern": f"^{SET_PATH.pattern}(?!\\n)$"},
                                                   "additionalProperties": {"not": _set_value_refused(0)}})

    @field_validator("set")
    @classmethod
    def _values(cls, v: dict[str, Any]) -> dict[str, Any]:
        for path, value in v.items():
            if not SET_PATH.fullmatch(path):
                raise ValueError(f"set: {path[:80]!r} is not a dotted parameter path")
            _check_value(path, value, 0)
        return v


#: an axis's form, as twin.sweep.parse_axis reads it: a dotted key, "=", something (what the scenario makes of
#: them, the twin says: a 422 invalid-scenario)
VARY_FORM = r"^\s*[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*\s*=[\s\S]*\S[\s\S]*$"


class SweepRequest(CampaignRequest):
    """A campaign at every point of a grid (as `workcell sweep`): `vary` holds the
    axes, each "KEY=START:STOP:N" or "KEY=V1,V2,..."; none: the scenario's [sweep]."""

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"scenario": "paper-1993", "trials": 500,
         "vary": ["hole.clearance_um=10:40:4", "strategy.hole_pattern=paper,two_diameters"]}]})
    vary: list[Annotated[str, Field(max_length=2000, json_schema_extra={"pattern": VARY_FORM})]] = Field(
        default_factory=list, max_length=8)
    trials: Annotated[int, Field(ge=1, le=1_000_000), INTEGRAL] | None = Field(
        None, description="trials per point (default: the scenario's sweep.trials, else campaign.trials)")


def _check_value(path: str, v: Any, depth: int) -> None:
    if depth > 3:
        raise ValueError(f"set.{path}: nested too deep")
    if isinstance(v, bool) or v is None:
        return
    if isinstance(v, float) and not math.isfinite(v):
        raise ValueError(f"set.{path}: not a finite number")
    if isinstance(v, (int, float)):
        if abs(v) > 1e12:
            raise ValueError(f"set.{path}: magnitude above 1e12")
        return
    if isinstance(v, str):
        if len(v) > 1000:
            raise ValueError(f"set.{path}: string longer than 1000 characters")
        return
    if isinstance(v, list):
        if len(v) > 100:
            raise ValueError(f"set.{path}: more than 100 items")
        for x in v:
            _check_value(path, x, depth + 1)
        return
    raise ValueError(f"set.{path}: values are numbers, strings, booleans or lists of them")


# ---- responses -------------------------------------------------------------------
#: the 202 of a job: where to follow it
LOCATION = {202: {"description": "accepted: follow the job at Location",
                  "headers": {"Location": {"description": "/api/jobs/{id}", "schema": {"type": "string"}}}}}

class Problem(Open):
    """RFC 9457 problem details (application/problem+json)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "type": "/problems/interlock", "title": "Refused by an interlock", "status": 409,
        "detail": "gripper: target (10.000, 230.000) mm would put its 120.0 mm footprint off the 800.0 x "
                  "1300.0 mm platen", "instance": "/api/modules/gripper/jog"}]})
    type: str
    title: str
    status: int
    detail: str
    instance: str | None = None


class XYZ(Open):
    x: float | None
    y: float | None
    z: float | None


class Pose(Open):
    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "module": "gripper", "reported_mm": {"x": 410.0, "y": 230.0, "z": 80.0},
        "true_mm": {"x": 409.62, "y": 234.31, "z": 80.0}, "t_s": 0.6}]})
    module: str
    reported_mm: XYZ
    true_mm: XYZ
    t_s: float | None


class JogCheck(Open):
    module: str
    allowed: bool
    reason: str | None = Field(description="why an interlock would refuse it")
    target_mm: XYZ
    target_theta_deg: float | None = Field(None, description="a turn: the theta it ends at (reported)")


class JogResponse(Pose):
    sensor_events: list[dict[str, Any]] = Field(description="beam and sniffer switches during the motion")


class EstopState(Open):
    engaged: bool
    cancelled_jobs: list[str] = Field(default_factory=list)


class Health(Open):
    status: Literal["ok"] = "ok"
    version: str
    scenario: str
    seed: int
    t_s: float | None
    time_scale: float | Literal["instant"]
    estop_engaged: bool
    busy: str | None
    viewer_url: str | None
    estop_port: int | None = Field(None, description="the stop line's port (POST /api/estop there engages the "
                                                     "e-stop on a listener of its own), or null if none is open")
    event_clients: int
    loop_lag: dict[str, Any] = Field(default_factory=dict, description="how late the event loop ran (ms): the "
                                     "worst this minute, of the last hour, and of each minute "
                                     "(server.hosting.looplag)")
    last_event_seq: int
    token_required: bool


class CellState(Open):
    """The whole cell: each module's reported and true pose, the beams, the
    calibration, parts, holes, the last estimates beside the truth, the e-stop."""

    scenario: str
    scenario_name: str
    seed: int
    t_s: float | None
    modules: dict[str, dict[str, Any]]
    beams: dict[str, dict[str, Any]]
    sniffer_reading: str
    calibration: dict[str, Any] | None
    parts: dict[str, Any]
    holes: list[dict[str, Any]]
    estimates: dict[str, Any]
    recovery: dict[str, Any] = Field(description="what POST /api/cell/recover would clear: tools below the safe "
                                     "height (`lowered`), the part held (`holding`), whether any (`needed`), and "
                                     "whether a stop (the e-stop, a cancel) cut a motion and left them (`stopped`)")
    estop: EstopState
    busy: str | None
    viewer_url: str | None
    time_scale: float | Literal["instant"]


class Report(Open):
    """A command's report: estimates beside the truth, errors in um."""


class Calibration(Open):
    calibrated: bool
    calibration: dict[str, Any] | None


class ScenarioSummary(Open):
    name: str
    valid: bool
    error: str | None = None
    title: str | None = None
    description: str | None = None
    rows: list[str] = Field(default_factory=list)


class ScenarioList(Open):
    default: str
    current: str
    scenarios: list[ScenarioSummary]


class ScenarioDetail(Open):
    name: str
    title: str
    description: str
    parameters: dict[str, Any]
    toml: str
