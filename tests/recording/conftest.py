"""Fixtures for the recorded-session tests: offline sessions recorded by the
server's own Recorder and CellHost (instant), apps over httpx with a data
folder of their own, and the golden recordings."""

from __future__ import annotations

import asyncio
import shutil
import threading
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest

from server.app import create_app
from server.hosting.bus import EventBus
from server.hosting.host import CellHost
from server.hosting.scenarios import ScenarioRegistry
from server.sessions.recorder import Recorder
from server.settings import Settings

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "tests" / "golden"
CALLER = {"host": "test", "authenticated": False}


def offline(folder: Path, scenario: str = "paper-1993", seed: int = 7) -> tuple[CellHost, Recorder]:
    """A hosted cell (instant) recorded into `folder`, as the server wires one."""
    host = CellHost(EventBus(), ScenarioRegistry(REPO / "scenarios"), time_scale=None)
    rec = Recorder(folder)
    rec.attach(host.bus, host)
    host.reset_cell(scenario, seed)
    return host, rec


def run(host: CellHost, name: str, **params):
    try:
        return host.execute(name, params, CALLER)
    except Exception as err:  # recorded as an error event
        return err


@pytest.fixture
def session(tmp_path) -> Callable[..., Path]:
    """`session(*steps, seed=7)`: record (command, params) steps offline; returns the closed file."""
    def make(*steps: tuple[str, dict], seed: int = 7, scenario: str = "paper-1993") -> Path:
        host, rec = offline(tmp_path / "recordings", scenario, seed)
        for name, params in steps:
            run(host, name, **params)
        path = rec.current_path
        rec.close("test")
        return path
    return make


@pytest.fixture
def golden(tmp_path) -> Callable[[str], Path]:
    """`golden(name)`: a copy of tests/golden/NAME.jsonl in a folder of its own."""
    def copy(name: str, folder: Path | None = None) -> Path:
        folder = folder or tmp_path / "golden"
        folder.mkdir(parents=True, exist_ok=True)
        return Path(shutil.copy(GOLDEN / f"{name}.jsonl", folder / f"{name}.jsonl"))
    return copy


class Client:
    """httpx against the app (ASGI), with the app's lifespan around it, run in an event
    loop of a thread of its own: the test's thread needs no event loop (a browser
    fixture of another suite may hold one there)."""

    def __init__(self, app):
        self.app = app
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name="test-app-loop", daemon=True)

    def _run(self, coro, timeout_s: float = 120.0):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def __enter__(self) -> Client:
        self.thread.start()

        async def enter():
            self._lifespan = self.app.router.lifespan_context(self.app)
            await self._lifespan.__aenter__()
            self._http = httpx.AsyncClient(transport=httpx.ASGITransport(app=self.app), base_url="http://testserver")
        self._run(enter())
        return self

    def __exit__(self, *exc) -> None:
        async def leave():
            await self._http.aclose()
            await self._lifespan.__aexit__(None, None, None)
        try:
            self._run(leave())
        finally:
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(10)
            self.loop.close()

    def request(self, method: str, url: str, **kw) -> httpx.Response:
        return self._run(self._http.request(method, url, **kw))

    def get(self, url: str, **kw) -> httpx.Response:
        return self.request("GET", url, **kw)

    def post(self, url: str, **kw) -> httpx.Response:
        return self.request("POST", url, **kw)

    def delete(self, url: str, **kw) -> httpx.Response:
        return self.request("DELETE", url, **kw)


def serve(data_dir: Path, **kw) -> Client:
    base = {"time_scale": "instant", "viewer": False, "seed": 7, "static_dir": None, "data_dir": data_dir,
            "allow_hosts": ("testserver",)}  # the in-process client's Host name
    base.update(kw)
    return Client(create_app(Settings(**base)))


@pytest.fixture
def app_with(tmp_path):
    """`with app_with(**settings) as client`: an app recording into tmp_path/data."""
    def make(**kw):
        return serve(kw.pop("data_dir", tmp_path / "data"), **kw)
    return make


def assert_problem(r: httpx.Response, status: int, kind: str | None = None) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json"), r.headers["content-type"]
    body = r.json()
    assert {"type", "title", "status", "detail"} <= set(body) and body["status"] == status
    if kind is not None:
        assert body["type"] == f"/problems/{kind}", body
    return body
