"""POST /api/insertions: the paper's whole cycle into one hole, as a job; GET: every one since the reset."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from server.api.deps import Caller, HostDep, RunnerDep, refused
from server.api.offloop import json_response
from server.api.paging import Cursor, cursor_value
from server.api.problems import responses
from server.api.results import InsertionJob, InsertionList
from server.api.schemas import LOCATION, InsertionRequest
from twin.errors import TwinError

router = APIRouter(prefix="/api/insertions", tags=["insertions"])
PAGE_MAX = 1000


@router.post("", status_code=202, response_model=InsertionJob,
             responses={**LOCATION, **responses(401, 404, 409, 422, 429)},
             summary="Insert a peg into a hole: the whole cycle, as a job")
async def insert(body: InsertionRequest, response: Response, host: HostDep, runner: RunnerDep, caller: Caller):
    """Localizes the sniffer first if that has not been done since the last reset,
    sniffs the hole, picks a peg from the bin, localizes it in passing and inserts.
    The job's result is the outcome, every estimate beside the truth and the
    cycle's time split (s). Answers 202 with `Location: /api/jobs/{id}`."""
    try:
        host.precheck_insert(body.hole, idle=runner.busy is None)
        job = runner.submit("insertion", "insert", {"hole": body.hole}, caller)
    except TwinError as err:  # refused at the door: recorded too
        refused(runner.bus, host, "insert", {"hole": body.hole}, caller, err)
        raise
    response.headers["Location"] = f"/api/jobs/{job.id}"
    return job.public()


@router.get("", response_model=InsertionList, responses=responses(422),
            summary="The insertions since the cell's last reset, oldest first, a page at a time")
async def list_insertions(host: HostDep,
                          limit: Annotated[int, Query(ge=1, le=PAGE_MAX, description="insertions per page")] = 200,
                          cursor: Cursor = None):
    """Each insertion's report (outcome, the true miss, the target and every estimate
    beside the truth, the cycle's split), oldest first: what a console shows after a
    reload, or a second operator sees on joining. `next_cursor` pages on."""
    start = cursor_value(cursor) or 0

    def build() -> dict:
        done = list(host.cell.insertions)
        page = done[start:start + limit]
        return {"insertions": page, "next_cursor": str(start + limit) if start + limit < len(done) else None}
    return await json_response(build)
