"""POST /api/campaigns: a Monte Carlo campaign, as a job (the cell is not used)."""

from __future__ import annotations

from fastapi import APIRouter, Response
from fastapi.concurrency import run_in_threadpool

from server.api.deps import Caller, HostDep, RunnerDep, SettingsDep
from server.api.problems import responses
from server.api.results import CampaignJob
from server.api.schemas import LOCATION, CampaignRequest

router = APIRouter(prefix="/api/campaigns", tags=["campaigns"])


@router.post("", status_code=202, response_model=CampaignJob,
             responses={**LOCATION, **responses(401, 404, 409, 422, 429)},
             summary="Run a campaign; its result is what `workcell run --json` prints")
async def campaign(body: CampaignRequest, response: Response, host: HostDep, runner: RunnerDep,
                   settings: SettingsDep, caller: Caller):
    """The scenario and its overrides are checked now (404, 422); the job's trials
    run in the server's campaign worker processes (`--campaign-processes`), not
    in the process that answers the API. Answers 202 with `Location: /api/jobs/{id}`."""
    sc = await run_in_threadpool(host.scenarios.load, body.scenario, body.set)
    params = {"scenario": body.scenario, "set": body.set,
              "trials": body.trials if body.trials is not None else sc.campaign.trials,
              "seed": body.seed if body.seed is not None else sc.campaign.seed}
    if params["trials"] > settings.max_campaign_trials:
        raise ValueError(f"trials: {params['trials']} is more than this server runs per row "
                         f"({settings.max_campaign_trials})")
    job = runner.submit_campaign(sc, params, caller)
    response.headers["Location"] = f"/api/jobs/{job.id}"
    return job.public()
