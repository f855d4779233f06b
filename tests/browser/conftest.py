"""Real-browser fixtures: the real app (server.app.create_app) under uvicorn on a
free loopback port, with its 3D viewer on another free port, and Debian's
headless Chromium driven by Playwright. Nothing here skips: a browser test
that cannot run fails. Screenshots go to test-artifacts/browser/."""

from __future__ import annotations

import gc
import os
import re
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest
import uvicorn
from playwright.sync_api import Browser, Page, expect, sync_playwright

from server.app import create_app
from server.settings import Settings

REPO = Path(__file__).resolve().parents[2]
ARTIFACTS = REPO / "test-artifacts" / "browser"
CHROMIUM = os.environ.get("WORKCELL_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


#: software WebGL (the embedded 3D view) on a small CI machine makes the page slow to settle
expect.set_options(timeout=15_000)


def pytest_configure(config):
    # registered in pyproject.toml too; this keeps --strict-markers happy if it is not
    config.addinivalue_line("markers", "browser: drives a real browser (headless Chromium through Playwright)")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class LiveServer:
    """A running app: `url`, an httpx `api` client, and `stop()`."""

    settings: Settings
    app: object = None
    server: uvicorn.Server | None = None
    thread: threading.Thread | None = None
    api: httpx.Client = field(init=False)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.settings.port}"

    def start(self) -> LiveServer:
        self.app = create_app(self.settings)
        config = uvicorn.Config(self.app, host="127.0.0.1", port=self.settings.port, log_level="warning",
                                ws="none", lifespan="on", timeout_graceful_shutdown=2)
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="uvicorn", daemon=True)
        self.thread.start()
        t0 = time.monotonic()
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() - t0 > 30:
                raise RuntimeError(f"the server did not start on {self.url}")
            time.sleep(0.02)
        self.api = httpx.Client(base_url=self.url, timeout=30.0)
        gc.freeze()  # as `workcell serve` does once started (server/main.py): no full collection stalls its threads
        return self

    def stop(self) -> None:
        self.api.close()
        bus = getattr(self.app.state, "bus", None)
        if bus is not None:
            bus.close_streams()  # open event streams would hold the shutdown
        self.server.should_exit = True
        self.thread.join(15)
        assert not self.thread.is_alive(), "the server did not shut down"

    def reset(self, seed: int = 5) -> dict:
        r = self.api.post("/api/cell/reset", json={"seed": seed})
        assert r.status_code == 200, r.text
        if self.api.get("/api/estop").json()["engaged"]:
            self.api.post("/api/estop/release")
        return r.json()

    def cell(self) -> dict:
        r = self.api.get("/api/cell")
        assert r.status_code == 200, r.text
        return r.json()


def make_server(tmp: Path, port: int | None = None, **kw) -> LiveServer:
    settings = Settings(host="127.0.0.1", port=port or free_port(), viewer_port=0, data_dir=tmp, seed=5, **kw)
    return LiveServer(settings).start()


@pytest.fixture(scope="module")
def instant_server(tmp_path_factory) -> Iterator[LiveServer]:
    """Motions take no wall time: insertions and campaigns finish at once."""
    srv = make_server(tmp_path_factory.mktemp("instant"), time_scale="instant")
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def paced_server(tmp_path_factory) -> Iterator[LiveServer]:
    """Motions play in real time (time_scale 1), so an e-stop can land inside one."""
    srv = make_server(tmp_path_factory.mktemp("paced"), time_scale=1.0)
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    # module scope, not session: while it runs, Playwright's sync API holds an asyncio
    # loop in the main thread, and the anyio tests that run after it need that thread free
    assert Path(CHROMIUM).exists(), f"{CHROMIUM} is missing: the browser tests need Debian's chromium"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser: Browser, request) -> Iterator[Page]:
    """A fresh page; its console errors are collected; a screenshot is saved at the end."""
    ctx = browser.new_context(viewport={"width": 1500, "height": 1100})
    pg = ctx.new_page()
    pg.errors = []  # type: ignore[attr-defined]
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))  # type: ignore[attr-defined]
    yield pg
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    name = re.sub(r"[^\w.-]+", "_", request.node.name)
    try:
        pg.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)
    finally:
        ctx.close()
    assert not pg.errors, f"the page raised: {pg.errors}"  # type: ignore[attr-defined]


def tid(name: str) -> str:
    return f'[data-testid="{name}"]'


def open_console(page: Page, server: LiveServer) -> None:
    page.goto(server.url + "/")
    page.wait_for_selector(tid("sse-status") + '[data-state="open"]', timeout=15_000)
    page.wait_for_function("() => document.querySelector('[data-testid=\"cell-id\"]').textContent.includes('seed')")
