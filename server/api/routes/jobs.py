"""GET /api/jobs, DELETE /api/jobs (cancel all), GET /api/jobs/{id}, DELETE /api/jobs/{id}."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Response

from server.api.deps import Caller, RunnerDep
from server.api.problems import responses
from server.api.results import Job, JobList

router = APIRouter(prefix="/api/jobs", tags=["jobs"])


@router.get("", response_model=JobList, summary="Every job the server remembers, oldest first")
async def list_jobs(runner: RunnerDep):
    return {"jobs": [j.public() for j in runner.list()]}


@router.delete("", response_model=JobList, responses=responses(401),
               summary="Cancel every job still queued or running")
async def cancel_all(runner: RunnerDep, caller: Caller):
    """As DELETE /api/jobs/{id} for each job not yet ended; answers the jobs as
    they stand once each has ended or 2 s have passed."""
    ids = runner.cancel_all()
    jobs = [runner.get(i) for i in ids]
    await asyncio.to_thread(lambda: [j.done.wait(2.0) for j in jobs])
    return {"jobs": [j.public() for j in jobs]}


@router.get("/{job_id}", response_model=Job, responses=responses(404),
            summary="A job's status, progress and result")
async def get_job(job_id: str, runner: RunnerDep):
    return runner.get(job_id).public()


@router.delete("/{job_id}", response_model=Job, responses={202: {"model": Job, "description": "still stopping"},
                                                          **responses(401, 404, 409)},
               summary="Cancel a job")
async def cancel_job(job_id: str, response: Response, runner: RunnerDep, caller: Caller):
    """A queued job never starts; a running insertion is stopped where it is (as an
    e-stop would stop it, without latching the e-stop); a running campaign stops at
    its next progress report. 200 once the job has ended, 202 while it is still
    stopping (poll GET /api/jobs/{id})."""
    job = runner.cancel(job_id)
    await asyncio.to_thread(job.done.wait, 2.0)
    if not job.done.is_set():
        response.status_code = 202
    return job.public()
