"""GET /api/scenarios and GET /api/scenarios/{name}: the scenario files on offer."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool

from server.api.deps import HostDep, SettingsDep
from server.api.problems import responses
from server.api.schemas import ScenarioDetail, ScenarioList

router = APIRouter(prefix="/api/scenarios", tags=["scenarios"])


@router.get("", response_model=ScenarioList, summary="Every scenario file, with its rows")
async def list_scenarios(host: HostDep, settings: SettingsDep):
    reg = host.scenarios

    def build():
        return [reg.summary(n) for n in reg.names()]
    return {"default": settings.scenario, "current": host.scenario_name, "scenarios": await run_in_threadpool(build)}


@router.get("/{name}", response_model=ScenarioDetail, responses=responses(404, 422),
            summary="One scenario: every parameter (defaults filled in) and the file")
async def get_scenario(name: str, host: HostDep):
    return await run_in_threadpool(host.scenarios.detail, name)
