"""The e-stop: POST /api/estop stops every motion at once; motion is refused until
POST /api/estop/release. Stopping is the safe direction: anyone who reaches the
server may engage it, with or without the token, with any Host name and from
any page; releasing needs the token like any motion. The stop line
(server.hosting.stopline, its own port) engages it by the same path."""

from __future__ import annotations

from fastapi import APIRouter, Request

from server.api.deps import AnyCaller, BusDep, Caller, HostDep
from server.api.problems import responses
from server.api.schemas import EstopState

router = APIRouter(prefix="/api/estop", tags=["estop"])


@router.get("", response_model=EstopState, summary="Is the e-stop engaged")
async def get_estop(host: HostDep):
    return {"engaged": host.estop_engaged}


@router.post("", response_model=EstopState,
             summary="Engage the e-stop: stop every motion now, refuse motion until released (no token needed)")
async def engage(request: Request, caller: AnyCaller):
    """Works at any moment, also in the middle of a job: the running motion is cut
    where it is, the running job fails with the reason, queued cell jobs are
    cancelled. Campaigns do not move the cell and go on. The same path as the
    stop line's (`--estop-port`), which no load on this API can hold up."""
    return request.app.state.stop.engage(caller)


@router.post("/release", response_model=EstopState, responses=responses(401),
             summary="Release the e-stop: motion is allowed again")
async def release(host: HostDep, bus: BusDep, caller: Caller):
    bus.publish({"type": "command", "t_s": host.cell.t_s, "command": "estop_release", "command_id": None,
                 "job_id": None, "params": {}, "caller": caller})
    host.release_estop()
    bus.publish({"type": "estop", "t_s": host.cell.t_s, "engaged": False, "cancelled_jobs": []})
    return {"engaged": False}
