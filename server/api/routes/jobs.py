"""GET /api/jobs (a page of summaries), DELETE /api/jobs (cancel all), GET /api/jobs/{id},
DELETE /api/jobs/{id}."""

from __future__ import annotations

import asyncio
from typing import Annotated, Literal

from fastapi import APIRouter, Query

from server.api.deps import Caller, RunnerDep
from server.api.offloop import json_response
from server.api.paging import Cursor, cursor_value
from server.api.problems import responses
from server.api.results import Job, JobList

router = APIRouter(prefix="/api/jobs", tags=["jobs"])
PAGE_DEFAULT, PAGE_MAX = 50, 500


@router.get("", response_model=JobList, responses=responses(422),
            summary="The jobs the server remembers, newest first, a page at a time, without their results")
async def list_jobs(runner: RunnerDep,
                    limit: Annotated[int, Query(ge=1, le=PAGE_MAX, description="jobs per page")] = PAGE_DEFAULT,
                    cursor: Cursor = None,
                    kind: Annotated[Literal["insertion", "campaign", "sweep"] | None, Query()] = None):
    """Each job's status, progress and error, not its result (`has_result` says whether
    GET /api/jobs/{id} has one). `next_cursor` pages on to older jobs."""
    before = cursor_value(cursor)

    def build() -> dict:
        jobs, after = runner.page(limit, before, kind)
        return {"jobs": [j.summary() for j in jobs], "next_cursor": None if after is None else str(after)}
    return await json_response(build)


@router.delete("", response_model=JobList, responses=responses(401),
               summary="Cancel every job still queued or running")
async def cancel_all(runner: RunnerDep, caller: Caller):
    """As DELETE /api/jobs/{id} for each job not yet ended; answers the jobs (summaries,
    newest first) as they stand once each has ended or 2 s have passed."""
    ids = runner.cancel_all()
    jobs = [runner.get(i) for i in ids]
    await asyncio.to_thread(lambda: [j.done.wait(2.0) for j in jobs])
    return await json_response(lambda: {"jobs": [j.summary() for j in sorted(jobs, key=lambda j: -j.seq)],
                                        "next_cursor": None})


@router.get("/{job_id}", response_model=Job, responses=responses(404),
            summary="A job's status, progress and result")
async def get_job(job_id: str, runner: RunnerDep):
    job = runner.get(job_id)
    return await json_response(job.public)


@router.delete("/{job_id}", response_model=Job, responses={202: {"model": Job, "description": "still stopping"},
                                                          **responses(401, 404, 409)},
               summary="Cancel a job")
async def cancel_job(job_id: str, runner: RunnerDep, caller: Caller):
    """A queued job never starts; a running insertion is stopped where it is (as an
    e-stop would stop it, without latching the e-stop); a running campaign stops at
    its next progress report. 200 once the job has ended, 202 while it is still
    stopping (poll GET /api/jobs/{id})."""
    job = runner.cancel(job_id)
    await asyncio.to_thread(job.done.wait, 2.0)
    return await json_response(job.public, 200 if job.done.is_set() else 202)
