"""The console as an operator uses it, in real headless Chromium against the real
server: the e-stop from any focus and the recovery after it, history that
survives a reload, the cycle's split, the 3D view's frame rate while the cell
moves, the alarm bar, the workflow hints, and the layout at three window sizes
(screenshots under test-artifacts/browser/)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, expect

from .conftest import ARTIFACTS, LiveServer, open_console, tid

pytestmark = pytest.mark.browser
GREYED = "greyed: the e-stop is engaged (press Release first)"


def wait_job(server: LiveServer, r, timeout_s: float = 120.0) -> dict:
    assert r.status_code == 202, r.text
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        job = server.api.get(r.headers["location"]).json()
        if job["status"] not in ("queued", "running"):
            assert job["status"] == "succeeded", job
            return job
        time.sleep(0.1)
    raise AssertionError("the job did not end")


def viewer_frame(page: Page):
    page.frame_locator(tid("viewer")).locator("canvas").first.wait_for(state="visible", timeout=30_000)
    return next(f for f in page.frames if "/viewer/" in f.url)


# ---- the e-stop ----------------------------------------------------------------------------------
def test_escape_with_the_keyboard_in_the_3d_view_engages_the_estop(page: Page, paced_server: LiveServer):
    paced_server.reset()
    open_console(page, paced_server)
    viewer_frame(page)
    page.locator(tid("viewer")).click(position={"x": 300, "y": 300})  # into the scene
    assert page.evaluate("document.activeElement.dataset.testid") == "viewer"  # the keyboard is in the view
    page.keyboard.press("Escape")
    t0 = time.monotonic()
    while not paced_server.api.get("/api/estop").json()["engaged"]:
        assert time.monotonic() - t0 < 5, "Escape inside the 3D view did not engage the e-stop"
        time.sleep(0.05)
    alarm = page.locator(tid("estop-alarm"))
    expect(alarm).to_be_visible()
    expect(alarm).to_have_attribute("data-state", "engaged")
    # every control that moves the cell is greyed, and says why; a campaign (no motion) is not
    for name in ("jog-gripper-x+", "jog-sniffer-go", "calibrate", "insert", "localize-hole"):
        expect(page.locator(tid(name))).to_be_disabled()
        expect(page.locator(tid(name))).to_have_attribute("title", GREYED)
    expect(page.locator(tid("campaign-run"))).to_be_enabled()
    expect(page.locator(tid("message")).filter(has_text="E-stop from the 3D view").first).to_be_visible()
    page.click(tid("estop-alarm-release"))
    expect(page.locator(tid("estop-state"))).to_have_attribute("data-engaged", "false")
    expect(page.locator(tid("jog-gripper-x+"))).to_be_enabled()
    assert not paced_server.api.get("/api/estop").json()["engaged"]


def test_after_a_stop_the_console_says_what_was_left_and_recovers_it(page: Page, instant_server: LiveServer):
    instant_server.reset()
    instant_server.api.post("/api/modules/gripper/jog", json={"dz_mm": -40}).raise_for_status()
    open_console(page, instant_server)
    page.click(tid("estop"))
    alarm = page.locator(tid("estop-alarm"))
    expect(alarm).to_have_attribute("data-state", "engaged")
    expect(page.locator(tid("estop-alarm-detail"))).to_contain_text("the gripper is down (z 40.00 mm)")
    # a jog refused meanwhile says which button to press, not which request to send
    page.locator(tid("jog-gripper-x+")).evaluate("b => { b.disabled = false; b.click(); }")  # (as a stale tab would)
    note = page.locator(tid("jog-gripper")).locator(tid("field-note"))
    expect(note).to_contain_text("press Release")
    expect(note).not_to_contain_text("POST /api")
    page.click(tid("estop-alarm-release"))
    expect(alarm).to_have_attribute("data-state", "recover")
    expect(page.locator(tid("estop-alarm-title"))).to_have_text("Released: a cycle was left part way")
    page.screenshot(path=str(ARTIFACTS / "recovery_offered.png"))
    # a reload (or another tab) offers it again: the server says the cell was stopped part way
    assert instant_server.cell()["recovery"]["stopped"] is True
    open_console(page, instant_server)
    expect(alarm).to_have_attribute("data-state", "recover")
    expect(page.locator(tid("recover"))).to_be_visible()
    expect(page.locator(tid("next-step"))).to_contain_text("press Recover")
    # "Leave as is" stays dismissed through the refreshes that follow (a jog here), not only until the next
    page.click(tid("recovery-dismiss"))
    expect(alarm).to_be_hidden()
    instant_server.api.post("/api/modules/sniffer/jog", json={"dx_mm": 1}).raise_for_status()
    expect(page.locator(tid("sniffer-reported-x"))).to_contain_text("651")
    expect(alarm).to_be_hidden()
    open_console(page, instant_server)  # a fresh page offers it again: the cell is still part way
    expect(alarm).to_have_attribute("data-state", "recover")
    page.click(tid("recover"))
    expect(alarm).to_be_hidden()
    assert instant_server.cell()["modules"]["gripper"]["reported_mm"]["z"] == pytest.approx(80.0)
    expect(page.locator(tid("message")).filter(has_text="Recover: done").first).to_contain_text("raised the gripper")
    assert instant_server.cell()["recovery"] == {"lowered": [], "holding": "none", "needed": False, "stopped": False}


def test_a_page_loaded_mid_insertion_follows_it_and_names_it_as_every_tab_does(browser: Browser,
                                                                                 paced_server: LiveServer):
    """An insertion started elsewhere (or before a reload): the page that loads
    meanwhile shows its status and progress to its end, under the same name as
    another tab gives it (job names come from the server's order of jobs)."""
    import re

    paced_server.reset()
    paced_server.api.post("/api/calibration/beams", json={"points_per_beam": 2}).raise_for_status()
    r = paced_server.api.post("/api/insertions", json={"hole": 1})
    assert r.status_code == 202
    pages = [browser.new_page(), browser.new_page()]
    try:
        for page in pages:
            open_console(page, paced_server)
        running = re.compile(r"^insertion \d+: running")
        for page in pages:
            expect(page.locator(tid("job-status"))).to_have_text(running, timeout=15_000)
            expect(page.locator(tid("job-progress"))).to_be_visible()
        name = pages[0].locator(tid("job-status")).inner_text().split(":")[0]
        assert pages[1].locator(tid("job-status")).inner_text().split(":")[0] == name
        paced_server.api.post("/api/estop").raise_for_status()  # its end: failed on the e-stop
        for page in pages:
            expect(page.locator(tid("job-status"))).to_have_text(re.compile(f"^{name}: failed"), timeout=15_000)
            expect(page.locator(tid("job-progress"))).to_be_hidden()
    finally:
        for page in pages:
            page.close()
        paced_server.api.post("/api/estop/release")


# ---- history from the server --------------------------------------------------------------------
def panels(page: Page) -> dict:
    return {name: page.locator(tid(name)).inner_text() for name in
            ("insertion-results", "localizations", "calibration", "table1", "holes-state")} | {
        "shots": page.locator(tid("scatter")).get_attribute("data-points")}


def test_a_reload_or_a_second_tab_shows_the_same_history(page: Page, browser: Browser, instant_server: LiveServer):
    instant_server.reset()
    instant_server.api.post("/api/calibration/beams").raise_for_status()
    wait_job(instant_server, instant_server.api.post("/api/insertions", json={"hole": 1}))
    wait_job(instant_server, instant_server.api.post("/api/campaigns", json={"scenario": "paper-1993", "trials": 10}))
    open_console(page, instant_server)
    expect(page.locator(tid("insertion-row"))).to_have_count(1)
    expect(page.locator(tid("table1-row"))).to_have_count(3)
    expect(page.locator(tid("loc-hole-1"))).to_be_visible()
    expect(page.locator(tid("calibration")).locator("tbody tr")).to_have_count(3)
    before = panels(page)
    assert before["shots"] == "1" and "filled" in before["holes-state"]
    page.reload()
    page.wait_for_selector(tid("sse-status") + '[data-state="open"]')
    expect(page.locator(tid("insertion-row"))).to_have_count(1)
    expect(page.locator(tid("table1-row"))).to_have_count(3)
    assert panels(page) == before
    other = browser.new_page(viewport={"width": 1500, "height": 1100})
    try:
        open_console(other, instant_server)
        expect(other.locator(tid("insertion-row"))).to_have_count(1)
        expect(other.locator(tid("table1-row"))).to_have_count(3)
        assert panels(other) == before
    finally:
        other.close()
    # a reset is a new cell: the last one's insertions leave every panel
    page.dblclick(tid("reset"))
    expect(page.locator(tid("reset"))).to_have_text("Confirm reset")  # a reset asks first: a double-click
    expect(page.locator(tid("insertion-row"))).to_have_count(1)       # does not confirm it
    page.wait_for_timeout(500)
    page.click(tid("reset"))
    expect(page.locator(tid("insertion-row"))).to_have_count(0)
    expect(page.locator(tid("scatter"))).to_have_attribute("data-points", "0")


def test_each_insertion_shows_where_its_cycle_went(page: Page, instant_server: LiveServer):
    instant_server.reset()
    instant_server.api.post("/api/calibration/beams").raise_for_status()
    open_console(page, instant_server)
    expect(page.locator(tid("hole-select"))).to_have_value("0")  # the first empty hole
    page.select_option(tid("hole-select"), "2")
    page.click(tid("insert"))
    row = page.locator(tid("insertion-row")).first
    expect(row).to_be_visible(timeout=20_000)
    split = instant_server.api.get("/api/insertions").json()["insertions"][-1]["cycle_s"]
    bar = row.locator(tid("cycle-split"))
    for part in ("localization", "transport", "sniffing"):
        rect = bar.locator(f'rect[data-part="{part}"]')
        expect(rect).to_have_count(1)
        expect(rect.locator("title")).to_contain_text(f"{split[part]:.2f} s")
    # the gripper's lane spans the cycle; the sniffer's runs beside it
    widths = bar.evaluate("""svg => { const w = {}; for (const r of svg.querySelectorAll('rect'))
        w[r.dataset.part] = Number(r.getAttribute('width')); return w; }""")
    full = float(bar.get_attribute("width")) - 2  # the drawn length of the whole cycle (1 px margins)
    lane = sum(widths.get(k, 0) for k in ("localization", "transport", "wait"))
    busy = split["localization"] + split["transport"] + split["wait"]
    assert lane == pytest.approx(full * busy / split["total"], abs=0.5)  # the gripper's lane spans the cycle
    assert busy == pytest.approx(split["total"], abs=0.01)
    assert widths["sniffing"] == pytest.approx(full * split["sniffing"] / split["total"], abs=0.5)
    expect(page.locator(tid("split-legend"))).to_contain_text("gripper waits for the sniffer")


# ---- the 3D view while the cell moves --------------------------------------------------------------
def frames_per_s(frame, seconds: float) -> float:
    n0, t0 = frame.evaluate("window.__workcellFrames"), time.monotonic()
    time.sleep(seconds)
    return (frame.evaluate("window.__workcellFrames") - n0) / (time.monotonic() - t0)


def test_the_3d_view_keeps_its_frame_rate_during_an_insertion(browser: Browser, paced_server: LiveServer):
    """Counted with requestAnimationFrame inside the viewer's frame, at 1600 x 1000:
    during an insertion (modules moving, beams switching, the sniffer's path
    growing) the view keeps at least 60% of its idle frame rate. Chromium
    renders WebGL in software here and the machine is shared: the motion is
    counted in 3 s windows, up to three while it lasts, and one must keep 60%
    (all are recorded). A view slow in motion (issue 11: 3.9 frames/s) fails
    every window."""
    paced_server.reset()
    paced_server.api.post("/api/calibration/beams", json={"points_per_beam": 2}).raise_for_status()
    page = browser.new_page(viewport={"width": 1600, "height": 1000})
    try:
        open_console(page, paced_server)
        frame = viewer_frame(page)
        time.sleep(3.0)  # the scene fades in
        idle = frames_per_s(frame, 3.0)
        r = paced_server.api.post("/api/insertions", json={"hole": 1})
        assert r.status_code == 202
        time.sleep(1.0)
        windows = [frames_per_s(frame, 3.0)]
        while max(windows) < 0.6 * idle and len(windows) < 3:
            windows.append(frames_per_s(frame, 3.0))
        job = paced_server.api.get(r.headers["location"]).json()
        assert job["status"] == "running", "the insertion ended before the measurement did"
        moving = max(windows)
        ratio = moving / idle
        (ARTIFACTS / "viewer_frame_rate.json").write_text(json.dumps(
            {"idle_fps": round(idle, 1), "moving_fps": [round(w, 1) for w in windows], "ratio": round(ratio, 3),
             "frame_url": frame.url}, indent=1))
        assert ratio >= 0.6, f"the 3D view fell to {moving:.1f} frames/s during motion ({idle:.1f} idle)"
        paced_server.api.post("/api/estop")
    finally:
        page.close()
        paced_server.api.post("/api/estop/release")


# ---- messages -----------------------------------------------------------------------------------------
def test_alarms_stay_in_their_bar_and_field_errors_beside_their_fields(page: Page, instant_server: LiveServer):
    instant_server.reset()
    open_console(page, instant_server)
    top = "el => el.getBoundingClientRect().top + window.scrollY"  # on the page, wherever it is scrolled
    view_top, ops_top = page.locator(tid("viewer")).evaluate(top), page.locator(tid("calibrate")).evaluate(top)
    for _ in range(4):  # four refusals: the layout does not move, the bar keeps them all
        page.fill(tid("jog-gripper-goto-x"), "10")
        page.click(tid("jog-gripper-go"))
    expect(page.locator(tid("alarms"))).to_have_attribute("data-count", "4")
    assert page.locator(tid("viewer")).evaluate(top) == view_top
    assert page.locator(tid("calibrate")).evaluate(top) == ops_top
    note = page.locator(tid("jog-gripper")).locator(tid("field-note"))
    expect(note).to_contain_text("off the 800.0 x 1300.0 mm platen")
    page.fill(tid("campaign-set"), "no equals sign")
    page.click(tid("campaign-run"))
    expect(page.locator(tid("campaign-run")).locator("xpath=ancestor::div[contains(@class,'op')]")
           .locator(tid("field-note"))).to_contain_text('"no equals sign" is not key=value')
    page.click(tid("alarm-ack-all"))
    expect(page.locator(tid("alarms"))).to_have_attribute("data-count", "0")
    page.click(tid("alarm-history"))
    expect(page.locator(tid("alarms")).locator(tid("message"))).to_have_count(5)  # kept, acknowledged
    # a jog that works clears the note beside its pad
    page.fill(tid("jog-gripper-goto-x"), "")
    page.click(tid("jog-gripper-x+"))
    expect(note).to_have_count(0)


def test_the_campaign_form_says_what_it_will_run_and_can_cancel(page: Page, instant_server: LiveServer):
    instant_server.reset()
    open_console(page, instant_server)
    expect(page.locator(tid("next-step"))).to_contain_text("Calibrate beams")
    page.fill(tid("campaign-trials"), "100000")
    expect(page.locator(tid("campaign-total"))).to_have_text("× 3 rows = 300,000 trials")
    page.click(tid("campaign-run"))
    expect(page.locator(tid("campaign-cancel"))).to_be_enabled()
    page.click(tid("campaign-cancel"))
    expect(page.locator(tid("campaign-status"))).to_contain_text("cancelled", timeout=20_000)
    jobs = instant_server.api.get("/api/jobs").json()["jobs"]  # newest first
    assert jobs[0]["kind"] == "campaign" and jobs[0]["status"] == "cancelled"
    expect(page.locator(tid("job-status"))).not_to_contain_text(jobs[0]["job_id"][:8])  # a name, not an id
    expect(page.locator(tid("job-status"))).to_contain_text("campaign")


def test_the_sweep_form_runs_a_grid_and_shows_its_plot_and_files(page: Page, instant_server: LiveServer):
    """The console's sweep (POST /api/sweeps): a bad axis is refused beside the
    axes field; a good grid runs, and its plot and its three files are shown."""
    instant_server.reset()
    open_console(page, instant_server)
    page.select_option(tid("campaign-scenario"), "paper-1993")
    page.fill(tid("sweep-vary"), "hole.nosuch=1,2")
    page.click(tid("sweep-run"))
    note = page.locator(tid("sweep-run")).locator("xpath=..").locator(tid("field-note"))
    expect(note).to_contain_text("unknown parameter 'hole.nosuch'")
    expect(page.locator(tid("sweep-run"))).to_be_enabled()
    page.fill(tid("sweep-vary"), "hole.clearance_um=20,30; strategy.hole_pattern=paper,two_diameters")
    page.fill(tid("sweep-trials"), "20")
    page.click(tid("sweep-run"))
    expect(page.locator(tid("sweep-status"))).to_contain_text("succeeded: 80 / 80 trials", timeout=60_000)
    plot = page.locator(tid("sweep-plot"))
    expect(plot).to_be_visible()
    page.wait_for_function("() => document.querySelector('[data-testid=sweep-plot]').naturalWidth > 300")
    job = instant_server.api.get(instant_server.api.get("/api/jobs").json()["jobs"][0]["location"]).json()
    assert job["kind"] == "sweep" and job["status"] == "succeeded" and len(job["result"]["points"]) == 4
    for k in ("png", "json", "csv"):
        href = page.locator(tid(f"sweep-file-{k}")).get_attribute("href")
        assert href == job["result"]["files"][k]
        assert instant_server.api.get(href).status_code == 200
    page.screenshot(path=str(ARTIFACTS / "sweep_form.png"), full_page=True)


# ---- playback: a recording after a reset -------------------------------------------------------------
def test_a_recording_made_after_a_reset_starts_at_its_own_first_event(page: Page, instant_server: LiveServer):
    instant_server.reset()
    instant_server.api.post("/api/modules/gripper/jog", json={"dx_mm": 200, "speed_mm_s": 5}).raise_for_status()
    old_clock = instant_server.cell()["t_s"]
    assert old_clock > 35
    open_console(page, instant_server)
    sessions_before = len(instant_server.api.get("/api/sessions").json()["sessions"])
    # the list has loaded (before, it holds its one placeholder option)
    expect(page.locator(tid("pb-session")).locator("option")).to_have_count(sessions_before, timeout=10_000)
    instant_server.api.post("/api/cell/reset", json={"seed": 8}).raise_for_status()
    instant_server.api.post("/api/modules/gripper/jog", json={"dx_mm": 10}).raise_for_status()
    new_clock = instant_server.cell()["t_s"]
    # the list learns of the new recording by itself (no ↻)
    expect(page.locator(tid("pb-session")).locator("option")).to_have_count(sessions_before + 1, timeout=10_000)
    current = instant_server.api.get("/api/sessions").json()["sessions"][0]["id"]  # (newest first)
    page.select_option(tid("pb-session"), current)
    page.click(tid("pb-load"))
    expect(page.locator(tid("pb-duration"))).to_have_text(f"{new_clock:.3f}")
    marks = page.locator(tid("pb-markers")).locator(".pb-mark")
    expect(marks.first).to_be_visible()
    lefts = marks.evaluate_all("els => els.map(e => parseFloat(e.style.left))")
    assert min(lefts) == pytest.approx(0.0, abs=0.5)  # the reset opens the timeline, not its far right
    expect(page.locator(tid("pb-legend"))).to_contain_text("command")
    expect(page.locator(tid("pb-lane-gripper")).locator(".pb-span")).not_to_have_count(0)
    page.click(tid("pb-stop"))


# ---- the layout at three window sizes --------------------------------------------------------------------
@pytest.mark.parametrize("width,height", [(1600, 1000), (1280, 720), (800, 1000)])
def test_the_console_at_three_window_sizes(browser: Browser, instant_server: LiveServer, width, height):
    instant_server.reset()
    page = browser.new_page(viewport={"width": width, "height": height})
    try:
        open_console(page, instant_server)
        viewer_frame(page)
        page.click(tid("estop"))
        expect(page.locator(tid("estop-alarm"))).to_be_visible()
        lines = page.locator(tid("estop")).evaluate(
            "b => { const r = document.createRange(); r.selectNodeContents(b); return r.getClientRects().length; }")
        assert lines == 1, "E-STOP wraps"
        alarm = page.locator(tid("estop-alarm")).bounding_box()
        assert alarm["x"] <= 1 and alarm["width"] >= width - 20  # the latched alarm is full width
        if width >= 1280:  # Operations beside the 3D view, in the first screen
            ops = page.locator(tid("insert")).bounding_box()
            assert ops["y"] + ops["height"] <= height - 46, ops  # above the alarm bar
        time.sleep(2.0)
        page.screenshot(path=str(ARTIFACTS / f"console_{width}x{height}.png"))
        page.click(tid("estop-alarm-release"))
        expect(page.locator(tid("estop-state"))).to_have_attribute("data-engaged", "false")
    finally:
        page.close()


# ---- charts ----------------------------------------------------------------------------------------------
def download_text(page: Page, chart: str) -> str:
    with page.expect_download() as dl:
        page.locator(tid(chart)).locator(tid("csv")).click()
    return Path(dl.value.path()).read_text(encoding="utf-8")


def test_charts_have_axes_in_micrometres_a_close_up_and_csv(page: Page, instant_server: LiveServer):
    instant_server.reset()
    instant_server.api.post("/api/calibration/beams").raise_for_status()
    wait_job(instant_server, instant_server.api.post("/api/insertions", json={"hole": 1}))
    wait_job(instant_server, instant_server.api.post("/api/campaigns", json={
        "scenario": "paper-1993", "trials": 20, "set": {"modules.tooth_amplitude_um": 40}}))  # far from the paper
    open_console(page, instant_server)
    expect(page.locator(tid("scatter"))).to_have_attribute("data-points", "1")
    expect(page.locator(tid("scatter"))).to_have_attribute("data-axes", "x miss (µm) | y miss (µm)")
    expect(page.locator(tid("histograms")).locator(tid("histogram")).first).to_have_attribute(
        "data-axes", "radial error (µm) | count")
    rep = instant_server.api.get("/api/insertions").json()["insertions"][0]
    miss = download_text(page, "scatter").splitlines()
    assert miss[0] == "n,hole,x_um,y_um,inserted"
    assert [float(v) for v in miss[1].split(",")[2:4]] == pytest.approx(rep["outcome"]["miss_um"], abs=1e-6)
    # the hole's close-up: its sniff, edge points and both circles, in µm from the true centre
    expect(page.locator(tid("closeup-hole"))).to_have_value("hole:1")
    close = download_text(page, "closeup").splitlines()
    what = [line.split(",")[0] for line in close[1:]]
    assert what[:4] == ["P0", "P1", "P2", "P3"] and "true_centre" in what and what.count("path") >= 4
    hole = rep["hole_estimate"]
    fitted = next(line for line in close if line.startswith("fitted_centre")).split(",")
    assert [float(fitted[1]), float(fitted[2])] == pytest.approx(
        [hole["error_um"]["x"], hole["error_um"]["y"]], abs=0.01)
    # the fitted centre's sigma from its own fit: in the close-up's CSV and beside the estimate
    sigma = next(line for line in close if line.startswith("sigma_centre")).split(",")
    assert [float(sigma[1]), float(sigma[2])] == pytest.approx([hole["sigma_um"]["x"], hole["sigma_um"]["y"]], abs=1e-3)
    expect(page.locator(tid("loc-hole-1")).locator(tid("sigma"))).to_have_text(f"± {hole['sigma_um']['radial']:.2f}")
    page.check(tid("closeup-magnify"))
    expect(page.locator(tid("closeup")).locator("canvas")).to_have_count(1)
    # Table 1 marks a row whose interval misses the paper's figure (40 µm microstepping error: few insert)
    rows = page.locator(tid("table1-row"))
    expect(rows).to_have_count(3)
    expect(rows.first).to_have_attribute("data-agrees", "false")
    expect(rows.first).to_contain_text("⚠")
    errors = download_text(page, "campaign-errors").splitlines()
    assert errors[0] == "row,estimate,mean_um,p95_um,max_um" and len(errors) == 1 + 3 * 4


def test_a_jog_is_previewed_against_the_interlocks_before_it_is_sent(page: Page, instant_server: LiveServer):
    instant_server.reset()
    open_console(page, instant_server)
    preview = page.locator(tid("jog-gripper-preview"))
    page.fill(tid("jog-gripper-goto-x"), "10")
    expect(preview).to_have_attribute("data-state", "refused")
    expect(preview).to_contain_text("→ 10.00, 230.00, 80.00 mm: an interlock would refuse it")
    expect(preview).to_contain_text("off the 800.0 x 1300.0 mm platen")
    page.fill(tid("jog-gripper-goto-x"), "")
    page.click(tid("jog-gripper-step-10"))
    page.hover(tid("jog-gripper-x+"))
    expect(preview).to_have_attribute("data-state", "ok")
    expect(preview).to_contain_text("→ 410.00, 230.00, 80.00 mm: clear")
    assert instant_server.cell()["modules"]["gripper"]["reported_mm"]["x"] == pytest.approx(400.0)  # nothing moved
