"""What each job kind answers, as schemas of their own: an insertion's outcome
and estimates beside the truth, a campaign's rows, a sweep's points, and the
job models that carry them, told apart by `kind` (an OpenAPI discriminator).

They describe the dicts the twin already makes (`twin.cell.Cell.insert`,
`twin.campaign.run_campaign`, `twin.sweep.run_sweep`): extra keys pass through,
so a field the twin adds later reaches a client before its schema names it."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field

from server.api.schemas import Open

# ---- an insertion ------------------------------------------------------------------


class XYmm(Open):
    x_mm: float
    y_mm: float


class ErrorUm(Open):
    """Estimate minus truth, um."""

    x: float
    y: float
    radial: float


class Beside(Open):
    """An xy estimate beside the hidden truth."""

    estimate: XYmm
    truth: XYmm
    error_um: ErrorUm


class DiameterBeside(Open):
    estimate_mm: float
    truth_mm: float
    error_um: float


class AngleBeside(Open):
    estimate_deg: float
    truth_deg: float
    error_mrad: float


class Estimate(Beside):
    """A localization: the sniffer tip or the peg from its pass through the beams,
    or a hole from the sniffer's edge points."""

    what: Literal["sniffer", "peg", "hole"]
    module: str
    hole: int | None = Field(None, description="the hole's index (a hole's estimate)")
    diameter: DiameterBeside | None = Field(None, description="a round part's or hole's diameter")
    angle: AngleBeside | None = Field(None, description="a prism's or its hole's angle in its module's frame")
    edges_mm: list[XYmm] | None = Field(None, description="the hole's edge points P0-P3 (a hole's estimate)")


class Outcome(Open):
    inserted: bool
    attempted: bool = Field(description="false when the strategy declined to insert")
    declined: str | None = Field(description="why the strategy declined, if it did")
    radial_error_um: float | None = Field(description="the peg's true offset from the hole's axis at insertion")
    miss_um: list[float | None] | None = Field(None, description="the peg's axis minus the hole's, truly: [x, y]")
    margin_um: float = Field(description="the radial offset that still inserts")
    clearance_um: float
    angle_error_mrad: float | None = Field(None, description="a prism: its true angle off the hole's (modulo its "
                                                             "symmetry)")
    overlap_um: float | None = Field(None, description="a prism: how far its worst corner stood past its wall's "
                                                       "margin (negative: the room it had)")


class CycleSplit(Open):
    """Seconds of a cycle: its total and where it went (null where no trial measured it)."""

    total: float | None
    sniffing: float | None
    localization: float | None
    transport: float | None
    wait: float | None


class InsertionResult(Open):
    n: int | None = Field(None, description="this cell's insertion number since its reset, from 1")
    hole: int
    strategy: str
    outcome: Outcome
    target: Beside = Field(description="where the gripper went down, beside where it should have")
    cycle_s: CycleSplit
    hole_estimate: Estimate | None = None
    peg_estimate: Estimate | None = None
    sniffer_estimate: Estimate | None = None


class InsertionList(Open):
    insertions: list[InsertionResult] = Field(description="the insertions since the cell's reset, oldest first, "
                                                          "a page at a time")
    next_cursor: str | None = Field(None, description="pass as `cursor` for the next page; null: no more")


# ---- a campaign and a sweep -----------------------------------------------------------


class ErrorStats(Open):
    """The true error of an estimate over a row's trials, um."""

    mean: float
    p95: float
    max: float


class PaperFigure(Open):
    attempted: int
    successful: int


class RowStats(Open):
    """A campaign row's statistics (also each sweep point's)."""

    clearance_um: float
    chamfer: bool
    margin_um: float | None = Field(None, description="the radial offset that still inserts in this row")
    attempted: int
    successful: int
    success_rate: float
    success_rate_ci95: list[float] = Field(description="Wilson 95% interval [low, high]")
    paper: PaperFigure | None = None
    sensing_failed: int
    failures: dict[str, int] = Field(description="declined insertions by reason")
    refused: dict[str, int] = Field(description="trials an interlock or a failed step refused, by reason")
    picks_missed: int
    spiral_searches: int
    passes_flagged: int | None = None
    error_um: dict[str, ErrorStats | None] = Field(description="sniffer, hole, peg, insertion")
    uncertainty: dict[str, dict[str, float | None]] | None = Field(
        None, description="per estimate (sniffer, hole, peg, insertion): predicted_rms_um (from its own fit), "
                          "observed_rms_um and their ratio; miss_rate: predicted beside observed. Null where "
                          "the strategy's fits give no covariance (the paper's)")
    faults: dict[str, int | dict[str, int]] | None = Field(
        None, description="injected (trials where an injected fault acted), detected, inserted_on_fault, "
                          "false_alarms (flags where none acted), checks ({check: trials it flagged})")
    cycle_s: CycleSplit


class CampaignRow(RowStats):
    label: str


class CampaignResult(Open):
    scenario: str
    seed: int
    rows: list[CampaignRow]


class SweepAxis(Open):
    key: str
    values: list[Any]


class SweepPoint(RowStats):
    point: int
    settings: dict[str, Any] = Field(description="this point's value of each axis")


class SweepResult(Open):
    scenario: str
    seed: int
    trials: int
    axes: list[SweepAxis]
    points: list[SweepPoint]
    files: dict[str, str] = Field(description="json, csv, png: where to download each")


# ---- jobs -----------------------------------------------------------------------------


class JobBase(Open):
    job_id: str
    number: int = Field(0, description="its place among this server's jobs of its kind, from 1: "
                                       "'insertion 3' in every console tab")
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    params: dict[str, Any]
    progress: dict[str, Any]
    error: dict[str, Any] | None = None
    created_at: str | None = None
    started_at: str | None = None
    finished_at: str | None = None
    elapsed_s: float | None = None
    location: str


class InsertionJob(JobBase):
    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "job_id": "3f2c9a1b0d4e5f60", "kind": "insertion", "status": "running", "params": {"hole": 1},
        "progress": {"events": 12, "t_s": 3.2, "phase": "transport"}, "result": None, "error": None,
        "location": "/api/jobs/3f2c9a1b0d4e5f60"}]})
    kind: Literal["insertion"]
    result: InsertionResult | None = Field(None, description="once the job has succeeded")


class CampaignJob(JobBase):
    kind: Literal["campaign"]
    result: CampaignResult | None = Field(None, description="once the job has succeeded")


class SweepJob(JobBase):
    kind: Literal["sweep"]
    result: SweepResult | None = Field(None, description="once the job has succeeded")


#: any job, told apart by its kind
Job = Annotated[InsertionJob | CampaignJob | SweepJob, Field(discriminator="kind")]


class JobSummary(JobBase):
    """A job as a listing shows it: everything but its result (GET /api/jobs/{id} has that)."""
    kind: Literal["insertion", "campaign", "sweep"]
    has_result: bool = Field(description="whether GET /api/jobs/{id} carries a result")


class JobList(Open):
    jobs: list[JobSummary] = Field(description="newest first")
    next_cursor: str | None = Field(None, description="pass as `cursor` for the next (older) page; null: no more")
