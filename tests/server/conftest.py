"""Fixtures for the server tests: an app (fresh cell, instant time, no viewer)
driven in-process with httpx over ASGI, its lifespan run around each test."""

from __future__ import annotations

import asyncio
import tempfile
import time
from contextlib import asynccontextmanager
from pathlib import Path

import httpx
import pytest

from server.app import create_app
from server.settings import Settings

TERMINAL = ("succeeded", "failed", "cancelled")


@pytest.fixture
def anyio_backend():
    return "asyncio"


def make_settings(**kw) -> Settings:
    # the in-process clients call the app "testserver": a Host name it must be told to answer to
    base = {"time_scale": "instant", "viewer": False, "seed": 7, "static_dir": None, "allow_hosts": ("testserver",)}
    base.update(kw)
    return Settings(**base)


@asynccontextmanager
async def serve_app(**kw):
    with tempfile.TemporaryDirectory(prefix="workcell-test-") as tmp:
        kw.setdefault("data_dir", Path(tmp))
        app = create_app(make_settings(**kw))
        async with _running(app) as client:
            yield client


@asynccontextmanager
async def _running(app):
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as client:
            client.app = app
            yield client


@pytest.fixture
async def client():
    async with serve_app() as c:
        yield c


async def wait_job(client: httpx.AsyncClient, location: str, timeout_s: float = 20.0,
                   until=lambda job: job["status"] in TERMINAL) -> dict:
    t0 = time.monotonic()
    while True:
        r = await client.get(location)
        assert r.status_code == 200, r.text
        job = r.json()
        if until(job):
            return job
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"job did not reach the state in {timeout_s} s: {job}")
        await asyncio.sleep(0.01)


def assert_problem(r: httpx.Response, status: int, kind: str | None = None) -> dict:
    """An RFC 9457 problem: the media type and the members type/title/status/detail."""
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json"), r.headers["content-type"]
    body = r.json()
    for key in ("type", "title", "status", "detail"):
        assert key in body, body
    assert body["status"] == status
    assert "Traceback" not in r.text
    if kind is not None:
        assert body["type"] == f"/problems/{kind}", body
    return body


@pytest.fixture
def problem():
    """`problem(response, status, kind=None)`: assert an RFC 9457 problem, return its body."""
    return assert_problem


@pytest.fixture
def job_done():
    """`await job_done(client, location, ...)`: poll a job until it ends (or `until`)."""
    return wait_job


@pytest.fixture
def app_with():
    """`async with app_with(**settings) as client`: an app with other settings."""
    return serve_app
