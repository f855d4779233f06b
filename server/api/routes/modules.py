"""POST /api/modules/{module}/jog (GET .../jog/check previews one), and the gripper's pick and put-back."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError

from server.api.deps import Caller, HostDep, RunnerDep, run_command
from server.api.problems import responses
from server.api.schemas import (
    QUERY_RULE,
    Angle,
    Coord,
    JogCheck,
    JogRequest,
    JogResponse,
    Pose,
    Speed,
    Step,
    one_kind_rule,
)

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


@router.get("/{module}/jog/check", response_model=JogCheck, responses=responses(404, 409, 422),
            summary="Would this jog be allowed? Nothing moves", openapi_extra={QUERY_RULE: one_kind_rule()})
async def jog_check(module: str, host: HostDep, dx_mm: Annotated[Step | None, Query()] = None,
                    dy_mm: Annotated[Step | None, Query()] = None, dz_mm: Annotated[Step | None, Query()] = None,
                    x_mm: Annotated[Coord | None, Query()] = None, y_mm: Annotated[Coord | None, Query()] = None,
                    z_mm: Annotated[Coord | None, Query()] = None,
                    speed_mm_s: Annotated[Speed | None, Query()] = None,
                    dtheta_deg: Annotated[Angle | None, Query()] = None,
                    theta_deg: Annotated[Angle | None, Query()] = None):
    """The same step or target as POST .../jog takes, checked by the same interlocks
    against the cell as it stands: `allowed`, and the `reason` it would be refused
    (what the console shows before a jog is sent); an engaged e-stop refuses it too.
    409 while a command runs."""
    given = {k: v for k, v in {"dx_mm": dx_mm, "dy_mm": dy_mm, "dz_mm": dz_mm, "x_mm": x_mm, "y_mm": y_mm,
                               "z_mm": z_mm, "speed_mm_s": speed_mm_s, "dtheta_deg": dtheta_deg,
                               "theta_deg": theta_deg}.items() if v is not None}
    try:  # the body's model, for the query: its limits and its one-kind rule, answered as POST .../jog answers
        params = JogRequest(**given).params(module)
    except ValidationError as err:
        raise RequestValidationError([{**e, "loc": ("query", *e["loc"])} for e in err.errors()]) from None
    host.cell.module_index(module)  # 404 for an unknown module
    return await run_in_threadpool(host.check_jog, params)
