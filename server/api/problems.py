"""RFC 9457 problem details (`application/problem+json`) for every error: the
handlers that answer a twin or server error from `server.errors`' table, and
request validation and plain HTTP errors likewise. An unexpected fault is
logged with an incident id and answered as a problem, never a traceback."""

from __future__ import annotations

import logging
import uuid
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from server.errors import Overloaded, TooManyJobs, Unauthorized, problem, problem_for
from twin.errors import TwinError

log = logging.getLogger("workcell.server")
MEDIA_TYPE = "application/problem+json"


def response(body: dict[str, Any], headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(body, status_code=body["status"], media_type=MEDIA_TYPE, headers=headers)


def _headers(exc: BaseException) -> dict[str, str] | None:
    if isinstance(exc, Unauthorized):
        return {"WWW-Authenticate": 'Bearer realm="workcell"'}
    if isinstance(exc, TooManyJobs | Overloaded):
        return {"Retry-After": str(exc.retry_after_s)}
    return None


async def _twin_error(request: Request, exc: Exception) -> JSONResponse:
    body = problem_for(exc, request.url.path)
    if body["status"] >= 500 and not isinstance(exc, Overloaded):  # (a full house is no fault, and not logged)
        log.error("%s %s: %s", request.method, request.url.path, body["detail"])
    return response(body, _headers(exc))


async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = [{"loc": [str(p) for p in e.get("loc", ())], "msg": str(e.get("msg", "")),
               "type": str(e.get("type", ""))} for e in exc.errors()]
    detail = "; ".join(f"{'.'.join(e['loc'])}: {e['msg']}" for e in errors) or "invalid request"
    return response(problem(422, "validation-error", "The request is not valid", detail,
                            request.url.path, errors=errors))


async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    if exc.status_code == 400 and exc.__cause__ is not None:  # FastAPI's "error parsing the body"
        return await _validation(request, not_json(exc.__cause__))
    try:
        title = HTTPStatus(exc.status_code).phrase
    except ValueError:
        title = "HTTP error"
    body = problem(exc.status_code, "http-" + str(exc.status_code), title, str(exc.detail), request.url.path)
    body["type"] = "about:blank"
    headers = dict(exc.headers) if exc.headers else {}
    if exc.status_code == 405:  # every method of the path, not only the first route's
        headers["Allow"] = ", ".join(allowed_methods(request.app, request.url.path))
    return response(body, headers or None)


def not_json(cause: BaseException) -> RequestValidationError:
    """A body that is not JSON at all, as FastAPI answers a JSON syntax error (422,
    `json_invalid`): bytes that are not UTF-8, or nesting deeper than the parser goes."""
    why = ("not UTF-8" if isinstance(cause, UnicodeError) else
           "nested too deep" if isinstance(cause, RecursionError) else "not JSON")
    return RequestValidationError([{"type": "json_invalid", "loc": ("body",), "msg": f"JSON decode error: {why}",
                                    "input": {}}])


def allowed_methods(app, path: str) -> list[str]:
    """The methods some route of `app` takes at `path` (HEAD wherever GET is)."""
    methods: set[str] = set()

    def walk(routes) -> None:
        for route in routes:
            inner = getattr(route, "original_router", None)  # (an included router, in newer FastAPI)
            if inner is not None:
                walk(inner.routes)
                continue
            regex, ms = getattr(route, "path_regex", None), getattr(route, "methods", None)
            if regex is not None and ms and regex.match(path):
                methods.update(ms)

    walk(app.routes)
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


class Fallback:
    """The app behind the API's routes (the console's files, mounted at "/"): a path
    that an API route takes, asked with a method none of them takes, reaches it, and
    answers 405 with `Allow` (as it would without the console), not its 404."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and allowed_methods(scope["app"], scope["path"]):
            raise StarletteHTTPException(405)
        return await self.app(scope, receive, send)


class ProblemMiddleware:
    """Outermost safety net (inside Starlette's error middleware): an exception no
    handler took is logged with an incident id and answered as a problem."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        started = False

        async def _send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, _send)
        except Exception:
            incident = uuid.uuid4().hex[:12]
            log.exception("unexpected fault (incident %s) in %s %s", incident, scope.get("method"),
                          scope.get("path"))
            if started:
                return
            body = problem(500, "internal-fault", "Unexpected fault",
                           f"an unexpected fault; it was logged as incident {incident}", scope.get("path"),
                           incident=incident)
            await response(body)(scope, receive, send)


def install(app: FastAPI) -> None:
    app.add_exception_handler(TwinError, _twin_error)
    app.add_exception_handler(ValueError, _twin_error)
    app.add_exception_handler(RequestValidationError, _validation)
    app.add_exception_handler(StarletteHTTPException, _http)
    app.add_middleware(ProblemMiddleware)


#: OpenAPI `responses` entries for the problems a route may answer (the app
#: rewrites every error response's content to application/problem+json)
def responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    from server.api.schemas import Problem
    text = {401: "missing or wrong bearer token", 404: "unknown module, hole, job or scenario",
            409: "refused: interlock, e-stop, busy cell, or a strategy that could not complete",
            422: "invalid input, as this document says (validation-error: a body that is not JSON, wrong types, "
                 "unknown fields, non-finite or absurd numbers), or a well-formed request that the scenario or "
                 "the cell refuses (invalid-scenario, invalid-request: a parameter it has not got, a value out "
                 "of its range, a speed above its axis limit)"}
    return {s: {"model": Problem, "description": text.get(s, HTTPStatus(s).phrase)} for s in statuses}
