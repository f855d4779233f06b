"""POST /api/localize/sniffer, /peg and /hole: each returns an Estimate (estimate, truth, error)."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import Caller, HostDep, RunnerDep, run_command
from server.api.problems import responses
from server.api.results import Estimate
from server.api.schemas import HoleRequest

router = APIRouter(prefix="/api/localize", tags=["localize"])


@router.post("/sniffer", response_model=Estimate, responses=responses(401, 409),
             summary="Pass the sniffer tip through the beams (Algorithm 1)")
async def sniffer(runner: RunnerDep, caller: Caller):
    return await run_command(runner, "localize_sniffer", {}, caller)


@router.post("/peg", response_model=Estimate, responses=responses(401, 409),
             summary="Pass the held peg through the beams (picking one first if the gripper is empty)")
async def peg(runner: RunnerDep, caller: Caller):
    return await run_command(runner, "localize_peg", {}, caller)


@router.post("/hole", response_model=Estimate, responses=responses(401, 404, 409, 422),
             summary="Sniff a hole's edges and centre (Algorithm 2)")
async def hole(body: HoleRequest, host: HostDep, runner: RunnerDep, caller: Caller):
    host.cell.hole_index(body.hole)
    return await run_command(runner, "localize_hole", body.model_dump(), caller)
