"""Dependency aliases for the routers (`Annotated[..., Depends(...)]`)."""

from __future__ import annotations

import asyncio
import secrets
from typing import Annotated, Any

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from server.errors import Unauthorized, problem_for
from server.hosting.bus import EventBus
from server.hosting.host import CellHost
from server.hosting.jobs import JobRunner
from server.settings import Settings
from twin.errors import TwinError

_bearer = HTTPBearer(auto_error=False, description="required for POST and DELETE when the server has a token")


async def _settings(request: Request) -> Settings:
    return request.app.state.settings


async def _host(request: Request) -> CellHost:
    return request.app.state.host


async def _runner(request: Request) -> JobRunner:
    return request.app.state.runner


async def _bus(request: Request) -> EventBus:
    return request.app.state.bus


async def _view_url(request: Request) -> str | None:
    view = getattr(request.app.state, "view", None)
    return getattr(view, "url", None) if view is not None else None


def _who(request: Request, creds: HTTPAuthorizationCredentials | None) -> dict[str, Any]:
    """Who sends a request, as recorded with each command: address, whether its
    token matched, and the page origin and user agent it came with."""
    token = request.app.state.settings.token
    ok = bool(token and creds is not None and secrets.compare_digest(creds.credentials.encode(), token.encode()))
    return {"host": request.client.host if request.client else None, "authenticated": ok,
            "origin": request.headers.get("origin"), "user_agent": request.headers.get("user-agent")}


async def _caller(request: Request, creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
            ) -> dict[str, Any]:
    """Who sends a state-changing request; with a server token, it must match."""
    who = _who(request, creds)
    if request.app.state.settings.token and not who["authenticated"]:
        raise Unauthorized("this server requires 'Authorization: Bearer <token>' for POST and DELETE"
                           + ("" if creds is None else ": the token does not match"))
    return who


async def _anyone(request: Request, creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
            ) -> dict[str, Any]:
    """Who sends a request that anybody may send (the e-stop: the safe direction)."""
    return _who(request, creds)


SettingsDep = Annotated[Settings, Depends(_settings)]
HostDep = Annotated[CellHost, Depends(_host)]
RunnerDep = Annotated[JobRunner, Depends(_runner)]
BusDep = Annotated[EventBus, Depends(_bus)]
ViewUrl = Annotated[str | None, Depends(_view_url)]
Caller = Annotated[dict[str, Any], Depends(_caller)]
AnyCaller = Annotated[dict[str, Any], Depends(_anyone)]


async def run_command(runner: JobRunner, name: str, params: dict[str, Any], caller: dict[str, Any]) -> dict:
    """Run a cell command now in the worker thread (409 when the cell is busy: a
    refusal that is recorded too)."""
    try:
        fut = runner.call(name, params, caller)
    except TwinError as err:
        refused(runner.bus, runner.host, name, params, caller, err)
        raise
    return await asyncio.wrap_future(fut)


def refused(bus: EventBus, host: CellHost, name: str, params: dict[str, Any], caller: dict[str, Any],
            err: Exception) -> None:
    """Put a command refused at the door on the stream (and so in the recording)."""
    bus.publish({"type": "refused", "t_s": host.cell.t_s, "command": name, "params": params, "caller": caller,
                 "problem": problem_for(err)})
