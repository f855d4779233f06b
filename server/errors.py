"""The service's own errors and their RFC 9457 problem bodies, from one table:
each twin error class and each server error maps to a status and a title; its
`kind` names the problem's `type`. No FastAPI here: the API's handlers
(`server.api.problems`), the hosted cell and the jobs all answer with these."""

from __future__ import annotations

from typing import Any

from server.hosting.jsonable import jsonable
from server.sessions.format import RecordingError
from twin.errors import EstopEngaged, InterlockError, ScenarioError, StrategyError, TwinError, UnknownName

TYPE_BASE = "/problems/"


class ServerError(TwinError):
    """Errors of the service itself, mapped by `kind` like the twin's."""


class CellBusy(ServerError):
    kind = "cell-busy"


class Cancelled(ServerError):
    kind = "cancelled"


class JobFinished(ServerError):
    kind = "job-finished"


class Unauthorized(ServerError):
    kind = "unauthorized"


class InternalFault(ServerError):
    kind = "internal-fault"


class SessionInUse(ServerError):
    """The recording that is being written now (server.recorder)."""

    kind = "session-in-use"


class TooManyJobs(ServerError):
    """The job queue is full (server.hosting.jobs); try again later."""

    kind = "too-many-jobs"
    retry_after_s = 5


class Overloaded(ServerError):
    """The server serves as many of these at once as it may (event streams, connections); try again soon."""

    kind = "overloaded"
    retry_after_s = 2


class ViewerMissing(ServerError):
    """The 3D viewer's client page is not installed (GET /viewer/)."""

    kind = "viewer-missing"


class NoPlayback(ServerError):
    """A playback control with no recording loaded (server.playback)."""

    kind = "no-playback"


#: exception class -> (status, title); the first match in order wins. The problem's
#: `type` is the class's own `kind` (a plain ValueError: "invalid-request")
TABLE: list[tuple[type[BaseException], int, str]] = [
    (Unauthorized, 401, "A bearer token is required"),
    (TooManyJobs, 429, "Too many jobs queued"),
    (UnknownName, 404, "No such thing"),
    (ViewerMissing, 404, "The 3D viewer is not available"),
    (EstopEngaged, 409, "Stopped: the e-stop is engaged"),
    (CellBusy, 409, "The cell is busy with another command"),
    (Cancelled, 409, "Cancelled"),
    (JobFinished, 409, "The job has already finished"),
    (SessionInUse, 409, "The session is still being recorded"),
    (NoPlayback, 409, "No recording is loaded for playback"),
    (InterlockError, 409, "Refused by an interlock"),
    # a well-formed request that the cell's situation defeated (e.g. no hole near the guess)
    (StrategyError, 409, "The sensing strategy could not complete"),
    (ScenarioError, 422, "Invalid scenario"),
    (RecordingError, 422, "Not a readable recording"),
    (InternalFault, 500, "Unexpected fault"),
    (Overloaded, 503, "Too many at once"),
    (TwinError, 422, "The cell refused the request"),
    (ValueError, 422, "Invalid request"),
]


def problem(status: int, kind: str, title: str, detail: str, instance: str | None = None,
            **extra: Any) -> dict[str, Any]:
    body = {"type": TYPE_BASE + kind, "title": title, "status": status, "detail": detail}
    if instance:
        body["instance"] = instance
    body.update(jsonable(extra))
    return body


def problem_for(exc: BaseException, instance: str | None = None) -> dict[str, Any]:
    for cls, status, title in TABLE:
        if isinstance(exc, cls):
            kind = getattr(cls, "kind", "invalid-request")
            extra: dict[str, Any] = {}
            if isinstance(exc, UnknownName):
                extra = {"what": exc.what, "name": str(exc.name), "valid": exc.valid}
            return problem(status, kind, title, str(exc) or title, instance, **extra)
    return problem(500, "internal-fault", "Unexpected fault", "an unexpected fault; it was logged", instance)
