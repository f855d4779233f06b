"""Responses built and serialized off the event loop, in pieces.

A big body (a sweep's ten thousand points, a long event history) serialized on
the event loop holds every other request for as long as it takes; in a worker
thread it still holds the GIL for as long as one `json.dumps` call runs in C.
`json_response(build)` runs `build` in a worker thread and serializes its
result a piece at a time (`encode`: each element of the outer containers its
own `json.dumps`), so the loop, and the stop line's threads, get the GIL
between pieces. The bytes are those of Starlette's JSONResponse (compact,
UTF-8, no NaN)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from typing import Any

from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

#: containers this deep are split into their elements; below it, each is one json.dumps
SPLIT_DEPTH = 4


def _dumps(obj: Any) -> str:
    return json.dumps(obj, ensure_ascii=False, allow_nan=False, separators=(",", ":"))


def pieces(obj: Any, depth: int = 0) -> Iterator[str]:
    """The compact JSON of `obj`, as a sequence of strings whose join it is."""
    if depth < SPLIT_DEPTH and isinstance(obj, dict) and obj:
        yield "{"
        for i, (k, v) in enumerate(obj.items()):
            yield ("," if i else "") + _dumps(str(k)) + ":"
            yield from pieces(v, depth + 1)
        yield "}"
    elif depth < SPLIT_DEPTH and isinstance(obj, list | tuple) and obj:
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
