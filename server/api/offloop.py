"""Responses built and serialized off the event loop, in pieces.

A big body (a sweep's ten thousand points, a long event history) serialized on
the event loop holds every other request for as long as it takes; in a worker
thread it still holds the GIL for as long as one `json.dumps` call runs in C.
`json_response(build)` runs `build` in a worker thread and serializes its
result a piece at a time (`pieces`), so the loop, and the stop line's threads,
get the GIL between pieces. The bytes are those of Starlette's JSONResponse (compact,
UTF-8, no NaN)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from typing import Any

from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

#: dicts this near the top are split into their members (the outer structure: a few keys)
DICT_DEPTH = 2
#: lists this near the top, and longer than LIST_MIN, are split into their elements
LIST_DEPTH, LIST_MIN = 4, 16


def _dumps(obj: Any) -> str:
    return json.dumps(obj, ensure_ascii=False, allow_nan=False, separators=(",", ":"))


def pieces(obj: Any, depth: int = 0) -> Iterator[str]:
    """The compact JSON of `obj`, as a sequence of strings whose join it is: the
    outer dicts member by member, long lists element by element, each element
    (an event, a sweep's point, a job) one `json.dumps`."""
    if depth < DICT_DEPTH and isinstance(obj, dict) and obj:
        yield "{"
        for i, (k, v) in enumerate(obj.items()):
            yield ("," if i else "") + _dumps(str(k)) + ":"
            yield from pieces(v, depth + 1)
        yield "}"
    elif depth < LIST_DEPTH and isinstance(obj, list | tuple) and len(obj) > LIST_MIN:
        yield "["
        for i, v in enumerate(obj):
            if i:
                yield ","
            yield from pieces(v, depth + 1)
        yield "]"
    else:
        yield _dumps(obj)


def encode(obj: Any) -> bytes:
    return "".join(pieces(obj)).encode("utf-8")


async def json_response(build: Callable[[], Any], status_code: int = 200,
                        headers: dict[str, str] | None = None) -> Response:
    """`build()`'s result as a JSON response, built and serialized in a worker thread."""
    body = await run_in_threadpool(lambda: encode(build()))
    return Response(body, status_code=status_code, media_type="application/json", headers=headers)
