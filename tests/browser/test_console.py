"""The operator console in real headless Chromium, against the real server.

Each test resets the cell first (the servers are shared by the module) and
saves a screenshot of the whole page under test-artifacts/browser/."""

from __future__ import annotations

import time

import pytest
from playwright.sync_api import Page, expect

from .conftest import ARTIFACTS, LiveServer, free_port, make_server, open_console, tid

pytestmark = pytest.mark.browser


def wait_number(page: Page, testid: str, value: float, tol: float) -> None:
    """Wait until a panel number is within tol of value (the panel shows 3 decimals)."""
    page.wait_for_function(
        "([sel, v, tol]) => Math.abs(Number(document.querySelector(sel).textContent) - v) <= tol",
        arg=[tid(testid), value, tol])


def test_console_shows_the_3d_view(page: Page, instant_server: LiveServer):
    instant_server.reset()
    open_console(page, instant_server)
    viewer_url = instant_server.cell()["viewer_url"]
    assert viewer_url
    port = viewer_url.rsplit(":", 1)[1].strip("/")
    # viser's page served by this server under the other loopback name (its own renderer
    # process: see api.js), connected to the viewer's websocket under that name too
    src = page.locator(tid("viewer")).get_attribute("src")
    frame_page = f"http://localhost:{instant_server.settings.port}/viewer/"
    assert src.startswith(f"{frame_page}?websocket=ws%3A%2F%2Flocalhost%3A{port}"), src
    canvas = page.frame_locator(tid("viewer")).locator("canvas").first
    canvas.wait_for(state="visible", timeout=30_000)
    box = canvas.bounding_box()
    assert box and box["width"] > 300 and box["height"] > 300, box
    # connected to its server: the cell's scene arrived (its panel starts collapsed to a strip)
    frame = next(f for f in page.frames if "/viewer/" in f.url)
    frame.wait_for_function("() => window.__viserSceneTree && '/cell/gripper' in window.__viserSceneTree.getState()",
                            timeout=15_000)
    expect(page.frame_locator(tid("viewer")).get_by_text("Control panel")).to_be_visible()
    expect(page.locator(tid("gripper-reported-x"))).to_have_text("400.000")
    time.sleep(6.0)  # the software-rendered scene fades in slowly: let it settle for the screenshot
    page.locator(tid("viewer")).screenshot(path=str(ARTIFACTS / "viewer_at_home.png"))


def test_jog_moves_the_module_in_the_panel_and_the_api(page: Page, instant_server: LiveServer):
    instant_server.reset()
    open_console(page, instant_server)
    x0 = instant_server.cell()["modules"]["gripper"]["reported_mm"]["x"]
    expect(page.locator(tid("gripper-reported-x"))).to_have_text(f"{x0:.3f}")
    page.click(tid("jog-gripper-step-10"))
    page.click(tid("jog-gripper-x+"))
    expect(page.locator(tid("gripper-reported-x"))).to_have_text(f"{x0 + 10:.3f}")
    page.click(tid("jog-gripper-step-0.1"))
    page.click(tid("jog-gripper-y-"))
    # (the click posts the jog: wait for it to land before asking the API)
    expect(page.locator(tid("gripper-reported-y"))).to_have_text(f"{230.0 - 0.1:.3f}")
    y = instant_server.cell()["modules"]["gripper"]["reported_mm"]
    assert y["x"] == pytest.approx(x0 + 10) and y["y"] == pytest.approx(230.0 - 0.1)
    expect(page.locator(tid("gripper-reported-y"))).to_have_text(f"{y['y']:.3f}")
    # the true position moved with it and is shown beside the reported one
    true_x = instant_server.cell()["modules"]["gripper"]["true_mm"]["x"]
    wait_number(page, "gripper-true-x", true_x, 6e-4)
    # the sniffer's pad is its own
    page.click(tid("jog-sniffer-step-1"))
    page.click(tid("jog-sniffer-z-"))
    expect(page.locator(tid("sniffer-reported-z"))).to_have_text("79.000")
    assert instant_server.cell()["modules"]["sniffer"]["reported_mm"]["z"] == pytest.approx(79.0)


def test_interlock_refusal_is_shown_in_plain_words(page: Page, instant_server: LiveServer):
    instant_server.reset()
    open_console(page, instant_server)
    page.fill(tid("jog-gripper-goto-x"), "10")
    page.click(tid("jog-gripper-go"))
    msg = page.locator(tid("message")).filter(has_text="Refused by an interlock").first
    expect(msg).to_be_visible()
    expect(msg).to_contain_text("off the 800.0 x 1300.0 mm platen")
    expect(msg).to_contain_text("Move gripper to x 10")
    assert instant_server.cell()["modules"]["gripper"]["reported_mm"]["x"] == pytest.approx(400.0)
    # bad input is refused by the API's validation, also in words
    page.fill(tid("jog-sniffer-goto-z"), "1e9")
    page.click(tid("jog-sniffer-go"))
    expect(page.locator(tid("message")).filter(has_text="The request is not valid").first).to_be_visible()


def test_estop_during_a_motion_stops_it_and_refuses_jogs(page: Page, paced_server: LiveServer):
    paced_server.reset()
    open_console(page, paced_server)
    y0 = paced_server.cell()["modules"]["gripper"]["reported_mm"]["y"]
    page.fill(tid("jog-gripper-speed"), "10")
    page.fill(tid("jog-gripper-goto-y"), str(y0 + 150))  # 150 mm at 10 mm/s: 15 s of real time
    page.click(tid("jog-gripper-go"))
    expect(page.locator(tid("busy"))).to_contain_text("gripper moving", timeout=10_000)
    time.sleep(1.0)
    page.click(tid("estop"))
    expect(page.locator(tid("estop-state"))).to_have_attribute("data-engaged", "true")
    expect(page.locator(tid("message")).filter(has_text="Stopped: the e-stop is engaged").first).to_be_visible(
        timeout=5_000)
    state = paced_server.cell()
    y = state["modules"]["gripper"]["reported_mm"]["y"]
    assert state["estop"]["engaged"] is True
    assert y0 + 5 < y < y0 + 120, (y0, y)  # it stopped on the way
    expect(page.locator(tid("gripper-reported-y"))).to_have_text(f"{y:.3f}", timeout=5_000)
    time.sleep(0.5)
    assert paced_server.cell()["modules"]["gripper"]["reported_mm"]["y"] == pytest.approx(y)  # and stays
    # every jog is greyed while the e-stop is engaged, with the reason; the server refuses one anyway
    expect(page.locator(tid("jog-gripper-x+"))).to_be_disabled()
    expect(page.locator(tid("jog-gripper-x+"))).to_have_attribute(
        "title", "greyed: the e-stop is engaged (press Release first)")
    assert paced_server.api.post("/api/modules/gripper/jog", json={"dx_mm": 1}).status_code == 409
    assert paced_server.cell()["modules"]["gripper"]["reported_mm"]["x"] == pytest.approx(400.0)
    page.screenshot(path=str(ARTIFACTS / "estop_engaged.png"), full_page=True)
    # release: motion is allowed again
    page.click(tid("estop-release"))
    expect(page.locator(tid("estop-state"))).to_have_attribute("data-engaged", "false")
    page.fill(tid("jog-gripper-speed"), "")
    page.click(tid("jog-gripper-step-1"))
    page.click(tid("jog-gripper-x+"))
    expect(page.locator(tid("gripper-reported-x"))).to_have_text("401.000", timeout=5_000)


def test_an_insertion_adds_its_result_row(page: Page, instant_server: LiveServer):
    instant_server.reset()
    open_console(page, instant_server)
    page.click(tid("calibrate"))
    expect(page.locator(tid("calibrated"))).to_have_text("yes (gripper)")
    expect(page.locator(tid("calibration")).locator("tbody tr")).to_have_count(3)
    page.select_option(tid("hole-select"), "1")
    page.click(tid("insert"))
    row = page.locator(tid("insertion-row")).first
    expect(row).to_be_visible(timeout=20_000)
    expect(page.locator(tid("insertion-row"))).to_have_count(1)
    expect(row.locator("td").nth(1)).to_have_text("1")
    job = instant_server.api.get(instant_server.api.get("/api/jobs").json()["jobs"][0]["location"]).json()
    assert job["status"] == "succeeded"
    outcome = job["result"]["outcome"]
    expect(row.locator(tid("insertion-outcome"))).to_have_text("inserted" if outcome["inserted"] else "missed")
    expect(row.locator("td").nth(3)).to_have_text(f"{outcome['radial_error_um']:.2f}")
    # the plots: the peg's miss against the clearance circle, and the histograms
    expect(page.locator(tid("scatter"))).to_have_attribute("data-points", "1")
    expect(page.locator(tid("histograms")).locator(tid("histogram"))).to_have_count(4)
    expect(page.locator(tid("holes-state"))).to_contain_text("1 filled" if outcome["inserted"] else "1 empty")
    # the estimates beside the truth
    expect(page.locator(tid("loc-hole-1"))).to_be_visible()
    view = page.frame_locator(tid("viewer"))
    view.get_by_text("Control panel").click()  # the view's panel starts collapsed: open it
    view.get_by_text("inserted").first.wait_for(timeout=15_000)  # its inset of the last insertion
    time.sleep(6.0)  # (see above)
    page.locator(tid("viewer")).screenshot(path=str(ARTIFACTS / "viewer_after_insertion.png"))
    # inserting into a filled hole is refused with the reason
    if outcome["inserted"]:
        page.click(tid("insert"))
        expect(page.locator(tid("message")).filter(has_text="already filled").first).to_be_visible()


def test_a_campaign_fills_table_1_beside_the_paper(page: Page, instant_server: LiveServer):
    instant_server.reset()
    open_console(page, instant_server)
    expect(page.locator(tid("campaign-scenario"))).to_have_value("paper-1993")
    page.fill(tid("campaign-trials"), "20")
    page.click(tid("campaign-run"))
    rows = page.locator(tid("table1-row"))
    expect(rows).to_have_count(3, timeout=60_000)
    expect(rows.first).to_contain_text("25 um, no chamfer")
    expect(rows.first.locator("td").nth(3)).to_contain_text("/ 20")
    expect(rows.first.locator("td").nth(6)).to_have_text("99 / 100")  # the paper's figure
    expect(page.locator(tid("campaign-progress"))).to_have_js_property("value", 1)
    expect(page.locator(tid("campaign-status"))).to_contain_text("succeeded: 60 / 60 trials")
    expect(page.locator(tid("campaign-errors")).locator("canvas")).to_have_count(1)
    # a bad override is refused with the scenario's own words
    page.fill(tid("campaign-set"), "hole.no_such_thing=3")
    page.click(tid("campaign-run"))
    expect(page.locator(tid("message")).filter(has_text="no_such_thing").first).to_be_visible()


def test_the_console_reconnects_when_the_server_restarts(page: Page, tmp_path):
    port = free_port()
    first = make_server(tmp_path / "a", port=port, time_scale="instant")
    try:
        open_console(page, first)
        expect(page.locator(tid("cell-id"))).to_contain_text("seed 5")
        first.api.post("/api/modules/gripper/jog", json={"dx_mm": 5})
        expect(page.locator(tid("gripper-reported-x"))).to_have_text("405.000")
    finally:
        first.stop()
    expect(page.locator(tid("sse-status"))).not_to_have_attribute("data-state", "open", timeout=10_000)
    second = make_server(tmp_path / "b", port=port, time_scale="instant")
    try:
        second.reset(seed=9)
        expect(page.locator(tid("sse-status"))).to_have_attribute("data-state", "open", timeout=20_000)
        expect(page.locator(tid("cell-id"))).to_contain_text("seed 9", timeout=10_000)
        expect(page.locator(tid("gripper-reported-x"))).to_have_text("400.000")
        # live again: an event from the new server reaches the panel
        second.api.post("/api/modules/gripper/jog", json={"dx_mm": -3})
        expect(page.locator(tid("gripper-reported-x"))).to_have_text("397.000")
        expect(page.locator(tid("event-log"))).to_contain_text("command_result")
    finally:
        second.stop()


def test_a_square_peg_cell_operates_in_the_console(page: Page, instant_server: LiveServer):
    """The cell reset to scenarios/square-peg.toml: calibrate and insert from the
    console; the result row, the hole's and the peg's angle errors (mrad) in the
    localizations table, the 3D view drawing the prisms (a screenshot, looked at)."""
    r = instant_server.api.post("/api/cell/reset", json={"scenario": "square-peg", "seed": 5})
    assert r.status_code == 200, r.text
    try:
        open_console(page, instant_server)
        page.locator(tid("jog-gripper-theta+")).hover()  # previewed, then turned: +1 deg
        expect(page.locator(tid("jog-gripper-preview"))).to_contain_text("θ 1.00°")
        page.click(tid("jog-gripper-theta+"))
        t0 = time.monotonic()
        while instant_server.cell()["modules"]["gripper"].get("theta_deg", {}).get("reported") != 1.0:
            assert time.monotonic() - t0 < 10, "the theta key did not turn the gripper"
            time.sleep(0.1)
        page.click(tid("jog-gripper-theta-"))
        page.click(tid("calibrate"))
        expect(page.locator(tid("calibrated"))).to_have_text("yes (gripper)")
        page.select_option(tid("hole-select"), "1")
        page.click(tid("insert"))
        row = page.locator(tid("insertion-row")).first
        expect(row).to_be_visible(timeout=30_000)
        job = instant_server.api.get(instant_server.api.get("/api/jobs").json()["jobs"][0]["location"]).json()
        assert job["status"] == "succeeded" and "angle_error_mrad" in job["result"]["outcome"]
        for what in ("loc-hole-1", "loc-peg"):
            expect(page.locator(tid(what)).locator("td").last).to_contain_text("mrad")
        angle = job["result"]["hole_estimate"]["angle"]["error_mrad"]
        expect(page.locator(tid("loc-hole-1")).locator("td").last).to_have_text(f"{angle:.2f} mrad")
        view = page.frame_locator(tid("viewer"))
        view.get_by_text("Control panel").click()
        view.get_by_text("inserted" if job["result"]["outcome"]["inserted"] else "missed").first.wait_for(
            timeout=15_000)
        view.get_by_role("button", name="Fixture").click()  # the camera on the holes: the square peg in hole 1
        for close in view.locator(".mantine-Notification-closeButton").all():  # (viser's software-WebGL notice)
            close.click()
        time.sleep(4.0)
        page.locator(tid("viewer")).screenshot(path=str(ARTIFACTS / "viewer_square_peg.png"))
    finally:
        instant_server.api.post("/api/cell/reset", json={"scenario": "paper-1993", "seed": 5})
