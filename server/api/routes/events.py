"""GET /api/events: a Server-Sent Events stream of everything that happens, the
same events the viewer and the recorder consume.

Each event is one SSE message (the default `message` type, so `onmessage` sees
them all) whose `id` is the event's `seq` and whose data is the event as JSON,
with its own `type`. A client that reconnects sends `Last-Event-ID` (browsers
do) or `?since=SEQ` and gets what it missed from the history first."""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import APIRouter, Header, Query
from fastapi.responses import StreamingResponse

from server.api.deps import BusDep, SettingsDep
from server.api.offloop import json_response
from server.api.problems import responses
from server.errors import Overloaded
from server.hosting.bus import EventBus

router = APIRouter(prefix="/api/events", tags=["events"])


def _sse(bus: EventBus, ev: dict) -> str:
    return f"id: {ev['seq']}\ndata: {bus.json_of(ev)}\n\n"


@router.get("", response_class=StreamingResponse, summary="The event stream (text/event-stream)",
            responses={200: {"content": {"text/event-stream": {"schema": {"type": "string"}}},
                             "description": "one SSE message per event; id = seq"}, **responses(503)})
async def events(bus: BusDep, settings: SettingsDep,
                 since: Annotated[int | None, Query(ge=0, le=2**62, description="replay events after this seq")] = None,
                 follow: Annotated[bool, Query(description="false: send the replay, then end")] = True,
                 last_event_id: Annotated[str | None, Header(max_length=32)] = None):
    """At most `--max-event-streams` clients stream at once: beyond, 503 with Retry-After."""
    if follow and bus.clients >= settings.max_event_streams:
        raise Overloaded(f"{bus.clients} clients are streaming events, the most this server serves at once "
                         f"({settings.max_event_streams}); try again shortly, or read GET /api/events/history")
    start = since
    if start is None and last_event_id is not None and last_event_id.strip().isdigit():
        start = int(last_event_id.strip())

    async def stream():
        yield "retry: 2000\n\n"
        if start is not None and start + 1 < bus.oldest_seq():
            gap = {"type": "history_gap", "from_seq": start + 1, "to_seq": bus.oldest_seq() - 1}
            yield f"data: {json.dumps(gap)}\n\n"
        if not follow:
            for ev in bus.history(start or 0):
                yield _sse(bus, ev)
            return
        async for ev in bus.stream(start):
            yield ": keep-alive\n\n" if ev is None else _sse(bus, ev)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


@router.get("/history", summary="The kept history as JSON (for tests, recorders and late viewers)")
async def history(bus: BusDep, since: Annotated[int, Query(ge=0, le=2**62)] = 0,
                  limit: Annotated[int, Query(ge=1, le=100_000)] = 1000) -> dict:
    return await json_response(lambda: {"events": bus.history(since, limit), "last_seq": bus.last_seq})
