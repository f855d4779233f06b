"""POST /api/sweeps: a campaign at every point of a grid, as a job (twin.sweep);
GET /api/sweeps/{job_id}/{file}: its sweep.json, sweep.csv or sweep.png."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse

from server.api.deps import Caller, HostDep, RunnerDep, SettingsDep
from server.api.problems import responses
from server.api.results import SweepJob
from server.api.schemas import LOCATION, SweepRequest
from server.hosting.collector import long_lived
from twin.errors import UnknownName
from twin.sweep import axes_of, count_points, plan

router = APIRouter(prefix="/api/sweeps", tags=["sweeps"])
MEDIA = {"sweep.json": "application/json", "sweep.csv": "text/csv", "sweep.png": "image/png"}


@router.post("", status_code=202, response_model=SweepJob,
             responses={**LOCATION, **responses(401, 404, 409, 422, 429)},
             summary="Run a sweep: a campaign at every point of a grid of parameter values")
async def sweep(body: SweepRequest, response: Response, host: HostDep, runner: RunnerDep, settings: SettingsDep,
                caller: Caller):
    """The scenario, its overrides and every point of the grid are checked now (404, 422); the job's
    trials run in the server's campaign worker processes (`--campaign-processes`),
    and it writes sweep.json, sweep.csv and sweep.png, which its result lists.
    Answers 202 with `Location: /api/jobs/{id}`."""
    def check():  # off the event loop: parsing, counting (before building) and checking every point
        sc = host.scenarios.load(body.scenario, body.set)
        axes = axes_of(sc, body.vary)
        points = count_points(axes)
        trials = body.trials or (sc.sweep.trials if sc.sweep and sc.sweep.trials else sc.campaign.trials)
        if trials * points > settings.max_campaign_trials:
            raise ValueError(f"{points} points x {trials} trials is more than this server runs in one sweep "
                             f"({settings.max_campaign_trials} trials)")
        with long_lived():  # (the grid lives till its job ends: no full collection walks it)
            planned = plan(sc, axes)  # every point checked now: 422, not a failed job
        return sc, axes, trials, planned

    sc, axes, trials, planned = await run_in_threadpool(check)
    params = {"scenario": body.scenario, "set": body.set, "vary": body.vary, "trials": trials,
              "seed": body.seed if body.seed is not None else sc.campaign.seed}
    job = runner.submit_sweep(sc, axes, planned, params, caller, settings.data_dir / "sweeps")
    response.headers["Location"] = f"/api/jobs/{job.id}"
    return job.public()


@router.get("/{job_id}/{name}", response_class=FileResponse, responses={
    200: {"content": {m: {} for m in MEDIA.values()}, "description": "the sweep's file"}, **responses(404)},
    summary="A finished sweep's sweep.json, sweep.csv or sweep.png")
async def sweep_file(job_id: str, name: Literal["sweep.json", "sweep.csv", "sweep.png"], request: Request,
                     runner: RunnerDep, settings: SettingsDep):
    job = runner.get(job_id)
    path = settings.data_dir / "sweeps" / job.id / name
    if job.kind != "sweep" or not path.is_file():
        raise UnknownName("sweep file", f"{job_id}/{name}", list(MEDIA))
    return FileResponse(path, media_type=MEDIA[name])
