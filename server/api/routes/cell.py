"""GET /api/cell (the whole state), POST /api/cell/reset, POST /api/cell/recover."""

from __future__ import annotations

from fastapi import APIRouter, Body
from fastapi.concurrency import run_in_threadpool

from server.api.deps import Caller, HostDep, RunnerDep, SettingsDep, ViewUrl, run_command
from server.api.problems import responses
from server.api.schemas import CellState, RecoverRequest, Report, ResetRequest

router = APIRouter(prefix="/api/cell", tags=["cell"])


async def cell_state(host, runner, settings, viewer_url) -> dict:
    snap = await run_in_threadpool(host.snapshot)
    return {**snap, "scenario_name": host.scenario_name, "estop": {"engaged": host.estop_engaged},
            "busy": runner.busy, "viewer_url": viewer_url, "time_scale": settings.time_scale}


@router.get("", response_model=CellState, summary="The whole state of the cell, estimates beside the truth")
async def get_cell(host: HostDep, runner: RunnerDep, settings: SettingsDep, viewer_url: ViewUrl):
    return await cell_state(host, runner, settings, viewer_url)


@router.post("/reset", response_model=CellState, responses=responses(401, 404, 409, 422),
             summary="A fresh cell: new hidden truth from the seed, modules at home, nothing known")
async def reset(host: HostDep, runner: RunnerDep, settings: SettingsDep, viewer_url: ViewUrl, caller: Caller,
                body: ResetRequest | None = Body(None)):
    body = body or ResetRequest()
    name = body.scenario if body.scenario is not None else host.scenario_name
    host.scenarios.path(name)  # 404 before anything is queued
    seed = body.seed if body.seed is not None else host.cell.seed
    await run_command(runner, "reset", {"scenario": name, "seed": seed}, caller)
    return await cell_state(host, runner, settings, viewer_url)


@router.post("/recover", response_model=Report, responses=responses(401, 409, 422),
             summary="Clear what a stopped cycle left: raise both tools, put a held part back, optionally home")
async def recover(runner: RunnerDep, caller: Caller, body: RecoverRequest | None = Body(None)):
    """After an e-stop (once released) or a failed command mid-cycle: both tools go up
    to the safe height, a peg still in the gripper goes back to the bin (a pin to its
    holder), and with `home` both modules go home. The report says what was done."""
    body = body or RecoverRequest()
    return await run_command(runner, "recover", {"home": body.home}, caller)
