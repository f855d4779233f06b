"""The app factory: `create_app(settings)` returns a FastAPI app whose lifespan
builds the event bus, the hosted cell, the job runner and (if it imports and
is enabled) the 3D viewer; nothing is built at import time."""

from __future__ import annotations

import inspect
import logging
import os
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.responses import RedirectResponse
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles

import twin
from server.api import problems
from server.api.guard import ESTOP, STATE_CHANGING, RequestGuard
from server.api.routes import ROUTERS
from server.hosting.bus import EventBus
from server.hosting.host import CellHost
from server.hosting.jobs import JobRunner
from server.hosting.looplag import LoopLag
from server.hosting.scenarios import ScenarioRegistry
from server.hosting.stopline import StopLine, StopPath
from server.sessions.playback import Playback
from server.sessions.recorder import Recorder
from server.settings import Settings
from twin.pool import start_fork_server

log = logging.getLogger("workcell.server")

DESCRIPTION = """Operate the Workcell Twin: the simulated peg-in-hole cell of Paulos & Canny.

Positions are mm, errors um, times s, angles deg; every field carries its unit in its name.
Every error is an RFC 9457 `application/problem+json` body. With a server token, POST and
DELETE need `Authorization: Bearer <token>`. Jobs answer 202 with `Location: /api/jobs/{id}`.
A method that a path does not take answers 405, its `Allow` header naming those it does.
"""


def _start_view(settings: Settings, host: CellHost, bus: EventBus):
    if not settings.viewer:
        return None
    try:
        from server.view import CellView
        from server.view.door import ViewerDoor
    except ImportError as err:
        log.warning("3D viewer not available (%s): serving without it", err)
        return None
    try:
        kw = {"time_scale": settings.time_scale} if "time_scale" in inspect.signature(CellView).parameters else {}
        view = CellView(host.cell, settings.viewer_host, settings.viewer_port, door=ViewerDoor.from_settings(settings),
                        **kw)
    except Exception:
        log.exception("the 3D viewer did not start: serving without it")
        return None
    bus.subscribe(view.handle)
    host.on_reset.append(view.set_cell)
    host.on_restore.append(view.set_cell)
    return view


@asynccontextmanager
async def lifespan(app: FastAPI):
    settings: Settings = app.state.settings
    bus = EventBus(settings.history)
    host = CellHost(bus, ScenarioRegistry(settings.scenario_dir),
                    None if settings.instant else float(settings.time_scale), settings.max_motion_s)
    recorder = Recorder(settings.data_dir / "recordings", settings.recordings_max_bytes,
                        None if settings.recordings_max_age_days is None else settings.recordings_max_age_days * 86400)
    recorder.attach(bus, host)  # before the first reset, which starts the first recording
    host.reset_cell(settings.scenario, settings.seed)
    runner = JobRunner(host, bus, settings.max_jobs, settings.campaign_workers, settings.max_queued_jobs,
                       settings.job_ttl_s, settings.campaign_processes)
    runner.start()
    start_fork_server()  # (in the background: a campaign's workers fork from it, warm)
    app.state.bus, app.state.host, app.state.runner = bus, host, runner
    app.state.loop_lag = LoopLag().start()
    app.state.stop = StopPath(host, runner.estop, bus)
    app.state.stop_line = (None if settings.estop_port is None
                           else StopLine(app.state.stop, settings.host, settings.estop_port).start())
    app.state.view = _start_view(settings, host, bus)
    app.state.recorder = recorder
    app.state.playback = Playback(recorder.store, viewer=settings.viewer, host=settings.viewer_host,
                                  door=getattr(app.state.view, "door", None))
    try:
        yield
    finally:
        app.state.loop_lag.stop()
        if app.state.stop_line is not None:
            app.state.stop_line.close()
        bus.close_streams()
        host.stop_current()
        runner.stop()
        app.state.playback.close()
        recorder.close()
        if app.state.view is not None:
            try:
                app.state.view.close()
            except Exception:
                log.exception("closing the 3D viewer failed")


def _openapi(app: FastAPI):
    """Every error response is documented as what it is: a problem+json body."""
    def build() -> dict:
        if app.openapi_schema:
            return app.openapi_schema
        doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        ref = {"schema": {"$ref": "#/components/schemas/Problem"}}
        for path, item in doc.get("paths", {}).items():
            for method, op in item.items():
                rs = op.setdefault("responses", {})
                if (op.get("parameters") or op.get("requestBody")) and "422" not in rs:
                    rs["422"] = {"description": "invalid input"}
                rs.setdefault("403", {"description": "a Host name this server does not answer to; or, to a "
                                                     "state-changing request, a page of another origin"})
                if method.upper() in STATE_CHANGING and path != ESTOP:
                    rs.setdefault("413", {"description": "the request body is larger than the server's limit"})
                if op.get("requestBody"):
                    rs.setdefault("415", {"description": "the body is not application/json"})
                for code, r in rs.items():
                    if code[0] in "45":
                        r["content"] = {problems.MEDIA_TYPE: ref}
        schemas = doc.get("components", {}).get("schemas", {})
        for unused in ("HTTPValidationError", "ValidationError"):
            schemas.pop(unused, None)
        _bearer_where_required(doc, bool(app.state.settings.token))
        _integer_bounds(doc)
        _query_objects(doc)
        app.openapi_schema = doc
        return doc
    return build


def _bearer_where_required(doc: dict, token: bool) -> None:
    """The bearer token as this server asks for it: on POST and DELETE with a token
    (but the e-stop, which anyone may send), nowhere without one."""
    for path, item in doc.get("paths", {}).items():
        for method, op in item.items():
            if not token or (path == ESTOP and method == "post"):
                op.pop("security", None)
    if not token:
        doc.get("components", {}).pop("securitySchemes", None)


def _integer_bounds(node) -> None:
    """An integer's bounds written as integers: FastAPI's OpenAPI model holds every
    bound as a float (29.0; 2**63 as 9.223372036854776e18)."""
    if isinstance(node, dict):
        if node.get("type") == "integer":
            for key in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "multipleOf"):
                if isinstance(node.get(key), float) and node[key].is_integer():
                    node[key] = int(node[key])
        for v in node.values():
            _integer_bounds(v)
    elif isinstance(node, list):
        for v in node:
            _integer_bounds(v)


def _query_objects(doc: dict) -> None:
    """A query whose parameters depend on each other (`schemas.QUERY_RULE`) written as OpenAPI 3.1 can
    say it: one exploded form object (the same `?dx_mm=5&speed_mm_s=20` on the wire), required, whose
    schema has the rule; each field as the parameter had it, but not null (a query has no nulls)."""
    from server.api.schemas import QUERY_RULE
    for item in doc.get("paths", {}).values():
        for op in item.values():
            rule = op.pop(QUERY_RULE, None)
            if rule is None:
                continue
            query = [p for p in op["parameters"] if p["in"] == "query"]
            fields = {p["name"]: next(s for s in p["schema"].get("anyOf", [p["schema"]]) if s.get("type") != "null")
                      for p in query}
            op["parameters"] = [p for p in op["parameters"] if p["in"] != "query"] + [
                {"name": "query", "in": "query", "style": "form", "explode": True, "required": True,
                 "schema": {"type": "object", "properties": fields, "not": rule}}]


def operation_id(route: APIRoute) -> str:
    """A short, stable OpenAPI operation id (what a generated client names its
    functions): the route's function name, prefixed by its tag where the name
    alone does not say the resource (`cell_reset`, `estop_engage`, but `get_job`)."""
    tag, name = (route.tags[0] if route.tags else ""), route.name
    stem = str(tag).rstrip("s")
    if not tag or stem in name or len(os.path.commonprefix([stem, name])) >= 6:
        return name
    return f"{tag}_{name}"


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings.from_env()
    app = FastAPI(title="Workcell Twin", version=twin.__version__, description=DESCRIPTION, lifespan=lifespan,
                  generate_unique_id_function=operation_id)
    app.state.settings = settings
    app.state.view = None
    problems.install(app)
    app.add_middleware(RequestGuard, settings=settings)  # outermost: the door (server.api.guard)
    app.openapi = _openapi(app)
    for r in ROUTERS:
        app.include_router(r)
    static = settings.static_dir
    if static is not None and static.is_dir():
        app.mount("/", problems.Fallback(StaticFiles(directory=static, html=True)), name="console")
    else:
        @app.get("/", include_in_schema=False)
        async def root():
            return RedirectResponse("/docs")
    return app
