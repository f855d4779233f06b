"""The console's playback panel in real headless Chromium, against the real app
under uvicorn (with its viewers): load a recorded session, play, pause, step,
scrub, click an event marker, change speed and loop, stop. Nothing here skips."""

from __future__ import annotations

import re
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import uvicorn
from playwright.sync_api import Page, expect, sync_playwright

from server.app import create_app
from server.sessions.format import read
from server.sessions.playstate import Timeline
from server.settings import Settings

from .conftest import GOLDEN, REPO

pytestmark = pytest.mark.browser
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
SHOTS = REPO / "test-artifacts" / "recording"


def tid(name: str) -> str:
    return f'[data-testid="{name}"]'


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[tuple[str, httpx.Client]]:
    data = tmp_path_factory.mktemp("data")
    (data / "recordings").mkdir()
    (data / "recordings" / "insert.jsonl").write_bytes((GOLDEN / "insert.jsonl").read_bytes())
    port = free_port()
    app = create_app(Settings(host="127.0.0.1", port=port, viewer_port=0, data_dir=data, time_scale="instant"))
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", ws="none",
                                        lifespan="on", timeout_graceful_shutdown=2))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    t0 = time.monotonic()
    while not srv.started:
        assert thread.is_alive() and time.monotonic() - t0 < 30, "the server did not start"
        time.sleep(0.02)
    api = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0)
    yield f"http://127.0.0.1:{port}", api
    api.close()
    app.state.bus.close_streams()
    srv.should_exit = True
    thread.join(15)
    assert not thread.is_alive()


def in_own_thread(fn, *args) -> None:
    """Run `fn` in a thread of its own: Playwright's sync API refuses a thread whose
    asyncio loop is running, as it is where another suite's browser fixture lives."""
    out: dict = {}

    def target():
        try:
            fn(*args)
        except BaseException as err:  # re-raised in the test's thread
            out["error"] = err
    th = threading.Thread(target=target, name="playback-browser")
    th.start()
    th.join(300)
    assert not th.is_alive(), "the browser test did not finish in 300 s"
    if "error" in out:
        raise out["error"]


def with_page(body, *args) -> None:
    """Chromium, a page, `body(page, *args)`, a screenshot; no page error allowed."""
    assert Path(CHROMIUM).exists(), f"{CHROMIUM} is missing: the browser tests need Debian's chromium"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            pg = browser.new_page(viewport={"width": 1500, "height": 1300})
            errors: list[str] = []
            pg.on("pageerror", lambda e: errors.append(str(e)))
            try:
                body(pg, *args)
            finally:
                SHOTS.mkdir(parents=True, exist_ok=True)
                pg.screenshot(path=str(SHOTS / "playback-panel.png"), full_page=True)
            assert not errors, errors
        finally:
            browser.close()


def state(api: httpx.Client) -> dict:
    r = api.get("/api/playback")
    assert r.status_code == 200, r.text
    return r.json()


def shown_time(page: Page) -> float:
    return float(page.locator(tid("pb-time")).inner_text())


def test_playback_controls_in_the_console(server):
    in_own_thread(with_page, drive_the_panel, server)


def drive_the_panel(page: Page, server) -> None:
    url, api = server
    tl = Timeline(read(GOLDEN / "insert.jsonl"))
    live0 = api.get("/api/cell").json()
    page.goto(url + "/")
    panel = page.locator(tid("playback-panel"))
    expect(panel).to_be_visible()
    expect(page.locator(tid("pb-session") + ' option[value="insert"]')).to_have_count(1, timeout=15_000)
    page.select_option(tid("pb-session"), "insert")
    page.select_option(tid("pb-speed"), "0.5")
    page.click(tid("pb-load"))
    expect(page.locator(tid("pb-status"))).to_have_attribute("data-state", "playing", timeout=15_000)
    st = state(api)
    assert st["session"] == "insert" and st["speed"] == 0.5 and st["status"] == "playing"
    page.wait_for_function("() => Number(document.querySelector('[data-testid=\"pb-time\"]').textContent) > 0.2",
                           timeout=15_000)
    # pause: the playhead stays
    page.click(tid("pb-play"))
    expect(page.locator(tid("pb-status"))).to_have_attribute("data-state", "paused", timeout=10_000)
    # the recording's own 3D view (a second viewer), never the live one
    assert st["viewer_url"] and st["viewer_url"] != live0["viewer_url"]
    port = st["viewer_url"].rsplit(":", 1)[1].strip("/")  # viser's page from this server, on the playback's viewer
    expect(page.locator(tid("pb-viewer"))).to_have_attribute("src", re.compile(r"/viewer/\?websocket=ws%3A%2F%2F"
                                                                               rf"localhost%3A{port}(&|$)"))
    page.frame_locator(tid("pb-viewer")).locator("canvas").first.wait_for(state="visible", timeout=30_000)
    # event markers on the scrubber
    assert int(page.locator(tid("pb-markers")).get_attribute("data-count")) > 10
    t_paused = state(api)["t_s"]
    time.sleep(0.6)
    assert state(api)["t_s"] == t_paused
    expect(page.locator(tid("pb-time"))).to_have_text(f"{t_paused:.3f}")
    # step to the next event
    page.click(tid("pb-step"))
    want = tl.next_time(t_paused)
    expect(page.locator(tid("pb-time"))).to_have_text(f"{want:.3f}")
    assert state(api)["t_s"] == pytest.approx(want) and state(api)["status"] == "paused"
    first_log = page.locator(tid("pb-log") + " li").first
    assert float(first_log.locator(".t").inner_text()) == pytest.approx(want, abs=1e-3)
    page.click(tid("pb-step-back"))
    expect(page.locator(tid("pb-time"))).to_have_text(f"{tl.prev_time(want):.3f}")
    # the scrubber seeks; the recorded state there is shown
    target = round(tl.duration_s * 0.4, 3)
    page.eval_on_selector(tid("pb-scrubber"), """(el, v) => { el.value = v;
        el.dispatchEvent(new Event('input')); el.dispatchEvent(new Event('change')); }""", str(target))
    expect(page.locator(tid("pb-time"))).to_have_text(f"{target:.3f}")
    # (the panel shows the scrubber's value as it is dragged; the seek it then posts may land later)
    deadline = time.monotonic() + 10.0
    while abs(state(api)["t_s"] - target) > 1e-3 and time.monotonic() < deadline:
        time.sleep(0.05)
    at = state(api)["at"]
    assert at["t_s"] == pytest.approx(target, abs=1e-3)
    expect(page.locator(tid("pb-gripper-reported-x"))).to_have_text(f"{at['modules']['gripper']['reported_mm'][0]:.3f}")
    expect(page.locator(tid("pb-gripper-true-y"))).to_have_text(f"{at['modules']['gripper']['true_mm'][1]:.3f}")
    # a marker click: to the insertion's result, which the panel then shows
    marker = page.locator(tid("pb-markers") + ' .pb-mark[data-kind="insertion"]').last
    t_result = float(marker.get_attribute("data-t"))
    marker.click(force=True)
    expect(page.locator(tid("pb-time"))).to_have_text(f"{t_result:.3f}")
    expect(page.locator(tid("pb-insertions"))).to_contain_text("hole 0")
    # speed and loop
    page.select_option(tid("pb-speed"), "0.125")
    expect(page.locator(tid("pb-speed"))).to_have_value("0.125")
    for _ in range(200):
        if state(api)["speed"] == 0.125:
            break
        time.sleep(0.05)
    assert state(api)["speed"] == 0.125
    page.check(tid("pb-loop"))
    for _ in range(200):
        if state(api)["loop"]:
            break
        time.sleep(0.05)
    assert state(api)["loop"] is True
    page.click(tid("pb-play"))
    expect(page.locator(tid("pb-status"))).to_have_attribute("data-state", "playing")
    time.sleep(0.5)
    page.click(tid("pb-stop"))
    expect(page.locator(tid("pb-status"))).to_have_attribute("data-state", "stopped")
    assert state(api)["status"] == "stopped"
    live1 = api.get("/api/cell").json()
    assert live1["t_s"] == live0["t_s"] and live1["modules"] == live0["modules"]  # the live cell never moved
