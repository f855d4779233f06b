"""GET /api/health: is the service up, and where is the viewer."""

from __future__ import annotations

from fastapi import APIRouter, Request

import twin
from server.api.deps import BusDep, HostDep, RunnerDep, SettingsDep, ViewUrl
from server.api.schemas import Health

router = APIRouter(prefix="/api/health", tags=["health"])


@router.get("", response_model=Health, summary="Service health, the viewer's address")
async def health(request: Request, host: HostDep, runner: RunnerDep, bus: BusDep, settings: SettingsDep,
                 viewer_url: ViewUrl):
    cell = host.cell
    line = request.app.state.stop_line
    return {"status": "ok", "version": twin.__version__, "scenario": host.scenario_name, "seed": cell.seed,
            "t_s": cell.t_s, "time_scale": settings.time_scale, "estop_engaged": host.estop_engaged,
            "busy": runner.busy, "viewer_url": viewer_url, "estop_port": None if line is None else line.port,
            "event_clients": bus.clients, "loop_lag": request.app.state.loop_lag.report(),
            "last_event_seq": bus.last_seq, "token_required": bool(settings.token)}
