"""POST /api/modules/{module}/jog, and the gripper's pick and put-back."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import Caller, HostDep, RunnerDep, run_command
from server.api.problems import responses
from server.api.schemas import JogRequest, JogResponse, Pose

router = APIRouter(prefix="/api/modules", tags=["modules"])


@router.post("/{module}/jog", response_model=JogResponse, responses=responses(401, 404, 409, 422),
             summary="Move one module by a relative step or to an absolute target")
async def jog(module: str, body: JogRequest, host: HostDep, runner: RunnerDep, caller: Caller):
    """Answers with the new reported (and true) pose and the sensor switches the
    motion produced. Interlocks refuse the motion before it starts (409)."""
    host.cell.module_index(module)  # 404 for an unknown module
    return await run_command(runner, "jog", body.params(module), caller)


@router.post("/gripper/pick", response_model=Pose, responses=responses(401, 409),
             summary="Pick a peg from the parts bin and rise to transport height")
async def pick(runner: RunnerDep, caller: Caller):
    return await run_command(runner, "pick", {}, caller)


@router.post("/gripper/put-back", response_model=Pose, responses=responses(401, 409),
             summary="Return whatever the gripper holds to the parts bin")
async def put_back(runner: RunnerDep, caller: Caller):
    return await run_command(runner, "put_back", {}, caller)
