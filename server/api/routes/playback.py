"""Playback of a recorded session into a 3D view of its own (never the live cell):
POST /api/playback starts one; pause, resume, seek, step, speed, loop, stop
control it; GET /api/playback is its state (the playhead and the recorded state
there); GET /api/playback/timeline is the scrubber's event markers."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Depends, Request
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from server.api.deps import Caller
from server.api.problems import responses
from server.sessions.playback import SPEED_MAX, SPEED_MIN, Playback

router = APIRouter(prefix="/api/playback", tags=["playback"])


def _playback(request: Request) -> Playback:
    return request.app.state.playback


PlaybackDep = Annotated[Playback, Depends(_playback)]
Speed = Annotated[float, Field(ge=SPEED_MIN, le=SPEED_MAX, allow_inf_nan=False,
                               description="simulated seconds per wall second, 1/8 to 8")]
Time = Annotated[float, Field(ge=0, le=1e7, allow_inf_nan=False, description="simulated s from the session's start")]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class PlaybackRequest(Strict):
    model_config = ConfigDict(json_schema_extra={"examples": [{"session": "20250101-120000.000-abc123"},
                                                              {"session": "insert", "speed": 2.0, "start_s": 12.5}]})
    session: Annotated[str, Field(min_length=1, max_length=128, description="an id from GET /api/sessions")]
    speed: Speed = 1.0
    start_s: Time = 0.0
    loop: bool = False
    play: bool = Field(True, description="false: load paused at start_s")


class SeekRequest(Strict):
    t_s: Time


class StepRequest(Strict):
    direction: Literal[1, -1] = Field(1, description="1: to the next event; -1: to the previous one")


class SpeedRequest(Strict):
    speed: Speed


class LoopRequest(Strict):
    loop: bool


class PlaybackState(BaseModel):
    model_config = ConfigDict(extra="allow")
    session: str | None
    status: Literal["stopped", "playing", "paused", "ended"]
    t_s: float
    speed: float
    loop: bool
    duration_s: float | None
    viewer_url: str | None
    at: dict[str, Any] | None = Field(None, description="the recorded state at the playhead")


NEEDS = responses(401, 409, 422)


@router.post("", response_model=PlaybackState, responses=responses(401, 404, 422),
             summary="Play a recorded session back (replacing any playback)")
async def start(body: PlaybackRequest, pb: PlaybackDep, caller: Caller):
    return await run_in_threadpool(pb.load, body.session, body.speed, body.start_s, body.loop, body.play)


@router.get("", response_model=PlaybackState, summary="The playback's state and the recorded state at the playhead")
async def get_state(pb: PlaybackDep):
    return await run_in_threadpool(pb.state)


@router.get("/timeline", responses=responses(409), summary="Duration and event markers for the scrubber")
async def timeline(pb: PlaybackDep) -> dict:
    return await run_in_threadpool(pb.timeline)


@router.post("/pause", response_model=PlaybackState, responses=NEEDS, summary="Pause at the playhead")
async def pause(pb: PlaybackDep, caller: Caller):
    return await run_in_threadpool(pb.pause)


@router.post("/resume", response_model=PlaybackState, responses=NEEDS, summary="Play on (from the start, if ended)")
async def resume(pb: PlaybackDep, caller: Caller):
    return await run_in_threadpool(pb.resume)


@router.post("/seek", response_model=PlaybackState, responses=NEEDS, summary="Move the playhead to a time")
async def seek(body: SeekRequest, pb: PlaybackDep, caller: Caller):
    return await run_in_threadpool(pb.seek, body.t_s)


@router.post("/step", response_model=PlaybackState, responses=NEEDS, summary="Pause at the next (previous) event")
async def step(pb: PlaybackDep, caller: Caller, body: StepRequest | None = Body(None)):
    return await run_in_threadpool(pb.step, (body or StepRequest()).direction)


@router.post("/speed", response_model=PlaybackState, responses=NEEDS, summary="Set the speed (1/8 to 8)")
async def speed(body: SpeedRequest, pb: PlaybackDep, caller: Caller):
    return await run_in_threadpool(pb.set_speed, body.speed)


@router.post("/loop", response_model=PlaybackState, responses=NEEDS, summary="Loop at the end, or not")
async def loop(body: LoopRequest, pb: PlaybackDep, caller: Caller):
    return await run_in_threadpool(pb.set_loop, body.loop)


@router.post("/stop", response_model=PlaybackState, responses=NEEDS, summary="End the playback")
async def stop(pb: PlaybackDep, caller: Caller):
    return await run_in_threadpool(pb.stop)
