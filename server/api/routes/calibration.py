"""POST /api/calibration/beams and GET /api/calibration."""

from __future__ import annotations

from fastapi import APIRouter, Body

from server.api.deps import Caller, HostDep, RunnerDep, run_command
from server.api.problems import responses
from server.api.schemas import Calibration, CalibrationRequest, Report

router = APIRouter(prefix="/api/calibration", tags=["calibration"])


@router.post("/beams", response_model=Report, responses=responses(401, 404, 409, 422),
             summary="Calibrate the three beams with a known cylinder (paper 3.2.2)")
async def calibrate(host: HostDep, runner: RunnerDep, caller: Caller,
                    body: CalibrationRequest | None = Body(None)):
    """Each beam's fitted angle beside its true install angle, with the angle error
    (mrad), offset error (um) and fit residual (um). A new calibration voids earlier
    localizations of the sniffer and the peg."""
    body = body or CalibrationRequest()
    host.cell.module_index(body.module)
    return await run_command(runner, "calibrate", body.model_dump(), caller)


@router.get("", response_model=Calibration, summary="The current beam calibration, beside the truth")
def get_calibration(host: HostDep):
    with host.lock:
        rep = host.cell.calibration_report()
    return {"calibrated": rep is not None, "calibration": rep}
