"""Recorded sessions: GET /api/sessions, GET/DELETE /api/sessions/{id},
GET /api/sessions/{id}/events (its lines, streamed) and /export (MCAP, viser).
A damaged recording (a line unreadable or off its chain) is never passed off as
whole: `/events` stops before the damage, `/export` refuses it (409) unless
`partial=true`; both name the line in `X-Workcell-Damaged-Line`."""

from __future__ import annotations

import logging
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict, Field

from server.api.deps import Caller
from server.api.offloop import json_response
from server.api.problems import response, responses
from server.errors import problem
from server.sessions.export import FORMATS, export
from server.sessions.format import read, whole_lines
from server.sessions.recorder import Recorder
from twin.folders import NAME

log = logging.getLogger("workcell.server")
router = APIRouter(prefix="/api/sessions", tags=["sessions"])
DAMAGED = "X-Workcell-Damaged-Line"  # the header that names a damaged recording's first bad line


def _recorder(request: Request) -> Recorder:
    return request.app.state.recorder


RecorderDep = Annotated[Recorder, Depends(_recorder)]


class SessionSummary(BaseModel):
    model_config = ConfigDict(extra="allow")
    id: str
    started_at: str | None = None
    scenario: str | None = None
    seed: int | None = None
    duration_s: float | None = None
    event_count: int | None = None
    cut: bool | None = None
    live: bool = False


class SessionList(BaseModel):
    recording: str | None
    folder: str
    sessions: list[SessionSummary] = Field(description="newest first, a page at a time")
    next_cursor: str | None = Field(None, description="pass as `cursor` for the next (older) page; null: no more")


class SessionDetail(SessionSummary):
    header: dict[str, Any] | None = None


def _summary(recorder: Recorder, rec_id: str, base: dict | None = None) -> dict:
    """A recording's summary (from the sessions index while its file is unchanged)."""
    out = dict(base) if base is not None else recorder.index.summary(rec_id)
    out["live"] = rec_id == recorder.current_id
    if out["live"]:
        out["cut"] = False  # still being written: not cut, only not ended yet
    return out


@router.get("", response_model=SessionList, responses=responses(422),
            summary="The recorded sessions, newest first, a page at a time")
async def list_sessions(recorder: RecorderDep,
                        limit: Annotated[int, Query(ge=1, le=1000, description="sessions per page")] = 100,
                        cursor: Annotated[str | None, Query(max_length=128, pattern=f"^{NAME.pattern}$",
                                                            description="next_cursor of the page before")] = None):
    def build() -> dict:
        older = [s for s in reversed(recorder.index.summaries()) if cursor is None or s["id"] < cursor]
        page = [s if "error" in s else _summary(recorder, s["id"], s) for s in older[:limit]]
        return {"recording": recorder.current_id, "folder": str(recorder.folder), "sessions": page,
                "next_cursor": page[-1]["id"] if len(older) > limit else None}
    return await json_response(build)


@router.get("/{session_id}", response_model=SessionDetail, responses=responses(404, 422),
            summary="One session: its summary and header (scenario, seed, versions)")
async def get_session(session_id: str, recorder: RecorderDep):
    def build() -> dict:
        out = _summary(recorder, session_id)
        out["header"] = read(recorder.store.path(session_id)).header
        return out
    return await run_in_threadpool(build)


@router.get("/{session_id}/events", response_class=StreamingResponse, responses={
    200: {"content": {"application/x-ndjson": {"schema": {"type": "string"}}},
          "description": "the recording's lines: the header, then one event per line"}, **responses(404)},
    summary="The recording itself, streamed line by line (whole lines only)")
async def session_events(session_id: str, recorder: RecorderDep):
    """Up to a damaged line, never past it: the header `X-Workcell-Damaged-Line`
    then names it (the recording cannot be trusted from there on)."""
    path = recorder.store.path(session_id)
    headers = {"Content-Disposition": f'inline; filename="{session_id}.jsonl"'}
    rec = await run_in_threadpool(read, path)
    lines = whole_lines(path)
    if rec.damaged_line is not None:
        headers[DAMAGED] = str(rec.damaged_line)
        lines = (line for n, line in enumerate(whole_lines(path), start=1) if n < rec.damaged_line)
    return StreamingResponse(lines, media_type="application/x-ndjson", headers=headers)


@router.get("/{session_id}/export", response_class=Response, responses={
    200: {"content": {"application/octet-stream": {}, "text/html": {}},
          "description": "mcap: for Foxglove; html: a self-contained viser page; viser: a .viser file (with "
                         "`partial=true`, of a damaged recording: what precedes the damage, the line named in "
                         f"`{DAMAGED}`)"},
    **responses(404, 422),
    409: {**responses(409)[409], "description": "the recording is damaged (a line unreadable or off its chain): "
                                                "not exported without `partial=true`"}},
    summary="Export a session: MCAP (Foxglove) or a viser recording")
async def export_session(request: Request, session_id: str, recorder: RecorderDep,
                         format: Annotated[Literal["mcap", "html", "viser"], Query()] = "mcap",
                         fps: Annotated[float | None, Query(ge=0.5, le=120)] = None,
                         partial: Annotated[bool, Query(description="a damaged recording: export what precedes "
                                                                    "the damage")] = False):
    path = recorder.store.path(session_id)
    rec = await run_in_threadpool(read, path)
    headers: dict[str, str] = {}
    if rec.damaged_line is not None:
        headers[DAMAGED] = str(rec.damaged_line)
        if not partial:
            return response(problem(
                409, "recording-damaged", "The recording is damaged",
                f"line {rec.damaged_line} of session {session_id} is damaged ({rec.damage}): the recording "
                f"cannot be trusted from there on; partial=true exports the {len(rec.events)} events before it",
                request.url.path, damaged_line=rec.damaged_line, events_before=len(rec.events)), headers)
    data, info = await run_in_threadpool(export, rec, format, fps)
    if rec.damaged_line is not None:
        info = {"partial": True, "events": len(rec.events), **info}
    media, ext = FORMATS[format]
    return Response(data, media_type=media, headers={
        "Content-Disposition": f'attachment; filename="{session_id}{ext}"', **headers,
        "X-Workcell-Export": ", ".join(f"{k}={v}" for k, v in info.items() if not isinstance(v, dict))})


@router.delete("/{session_id}", status_code=204, responses=responses(401, 404, 409),
               summary="Delete a recorded session (not the one being recorded)")
async def delete_session(session_id: str, recorder: RecorderDep, caller: Caller):
    await run_in_threadpool(recorder.delete, session_id)
    return Response(status_code=204)
