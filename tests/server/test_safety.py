"""Safety and security of the server: each test reproduces a defect found against
a running server (the safety issue's items 1-4 and 8) and shows it mended.

1. another web page cannot drive the cell (Origin), nor a rebound DNS name (Host),
   nor a form post (Content-Type); each command records its origin and user agent
2. the e-stop works for anyone, token or not; release and motion need the token
3. a refused jog moves nothing, whatever leg of it was refused (property test)
4. speeds have a floor and a jog planned longer than a limit is refused
8. an e-stop that lands while a command begins is not lost (the race, with a delay injected)
"""

from __future__ import annotations

import threading
import time
from urllib.parse import urlsplit

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.errors import problem_for
from server.hosting.bus import EventBus
from server.hosting.host import CellHost
from server.hosting.scenarios import ScenarioRegistry
from server.settings import SCENARIO_DIR
from twin.errors import EstopEngaged

pytestmark = pytest.mark.anyio
EVIL = "http://evil.example"
TOKEN = "s3cret-token"


# ---- 1: the door ------------------------------------------------------------------------------
@pytest.mark.parametrize("path,body", [
    ("/api/estop/release", None), ("/api/calibration/beams", {}), ("/api/localize/sniffer", None),
    ("/api/modules/gripper/pick", None), ("/api/cell/reset", {"seed": 1}),
    ("/api/modules/gripper/jog", {"dx_mm": 1.0})])
async def test_a_page_of_another_origin_cannot_change_the_cell(client, problem, path, body):
    before = (await client.get("/api/cell")).json()
    kw = {} if body is None else {"json": body}
    problem(await client.post(path, headers={"Origin": EVIL}, **kw), 403, "cross-origin")
    problem(await client.post(path, headers={"Origin": "null"}, **kw), 403, "cross-origin")
    after = (await client.get("/api/cell")).json()
    assert after["t_s"] == before["t_s"] and after["modules"] == before["modules"]
    assert not [e for e in (await client.get("/api/events/history")).json()["events"] if e["type"] == "command"]


async def test_the_console_own_origin_and_clients_without_a_browser_pass(client):
    r = await client.post("/api/modules/gripper/jog", json={"dx_mm": 1.0},
                          headers={"Origin": "http://testserver", "User-Agent": "the-console/1"})
    assert r.status_code == 200, r.text
    assert (await client.post("/api/modules/gripper/jog", json={"dx_mm": 1.0})).status_code == 200
    cmd = [e for e in (await client.get("/api/events/history")).json()["events"] if e["type"] == "command"]
    assert cmd[0]["caller"]["origin"] == "http://testserver" and cmd[0]["caller"]["user_agent"] == "the-console/1"
    assert cmd[1]["caller"]["origin"] is None


@pytest.mark.parametrize("ctype,content", [
    ("application/x-www-form-urlencoded", b"dx_mm=5"), ("text/plain", b'{"dx_mm": 5}'),
    ("multipart/form-data; boundary=x", b"--x\r\n\r\n--x--"), (None, b'{"dx_mm": 5}')])
async def test_only_json_bodies_are_accepted(client, problem, ctype, content):
    headers = {} if ctype is None else {"Content-Type": ctype}
    problem(await client.post("/api/modules/gripper/jog", content=content, headers=headers), 415,
            "unsupported-media-type")
    problem(await client.post("/api/calibration/beams", content=content, headers=headers), 415)


@pytest.mark.parametrize("host", ["attacker.example", "evil.localhost.example", "192.168.1.5", ""])
async def test_a_host_name_the_server_does_not_answer_to_is_refused(client, problem, host):
    problem(await client.post("/api/modules/gripper/jog", json={"dx_mm": 5}, headers={"Host": host}), 403,
            "host-not-allowed")
    problem(await client.get("/api/cell", headers={"Host": host}), 403, "host-not-allowed")


async def test_loopback_names_and_allowed_hosts_are_answered(app_with):
    async with app_with(allow_hosts=("testserver", "cell.lab")) as c:
        for host in ("localhost:8000", "127.0.0.1", "[::1]:8000", "cell.lab:8000"):
            assert (await c.get("/api/cell", headers={"Host": host})).status_code == 200, host


async def test_a_body_beyond_the_limit_is_refused_before_it_is_read(app_with, problem):
    async with app_with(max_body_bytes=4096) as c:
        big = b'{"dx_mm": 1.0, "pad": "' + b"x" * 10_000 + b'"}'
        problem(await c.post("/api/modules/gripper/jog", content=big,
                             headers={"Content-Type": "application/json"}), 413, "body-too-large")
        assert (await c.post("/api/estop", content=big)).status_code == 200  # the e-stop takes anything


# ---- 2: the e-stop is the safe direction ------------------------------------------------------------
async def test_anyone_may_stop_the_cell_only_the_token_releases_it(app_with, problem):
    async with app_with(token=TOKEN) as c:
        r = await c.post("/api/estop", headers={"Origin": EVIL})
        assert r.status_code == 200 and r.json()["engaged"] is True
        problem(await c.post("/api/estop/release"), 401, "unauthorized")
        assert (await c.get("/api/estop")).json()["engaged"] is True
        good = {"Authorization": f"Bearer {TOKEN}"}
        assert (await c.post("/api/estop/release", headers=good)).json()["engaged"] is False
        hist = (await c.get("/api/events/history")).json()["events"]
        stop = next(e for e in hist if e["type"] == "command" and e["command"] == "estop")
        assert stop["caller"]["authenticated"] is False and stop["caller"]["origin"] == EVIL


# ---- 3: a refused jog moves nothing ----------------------------------------------------------------
async def test_the_issue_jog_that_moved_before_its_refusal(client, problem):
    before = (await client.get("/api/cell")).json()
    body = problem(await client.post("/api/modules/gripper/jog",
                                     json={"dx_mm": 5, "dz_mm": -10, "speed_mm_s": 100}), 422)
    assert "z limit" in body["detail"]
    after = (await client.get("/api/cell")).json()
    assert after["modules"] == before["modules"] and after["t_s"] == before["t_s"]


AXIS = st.one_of(st.none(), st.floats(-400, 400, allow_nan=False), st.sampled_from([0.0, 1e-9, 45.0, -90.0]))
SPEED = st.one_of(st.none(), st.floats(1e-4, 1000), st.sampled_from([0.01, 50.0, 300.0, 301.0]))


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(module=st.sampled_from(["gripper", "sniffer"]), rel=st.booleans(), a=AXIS, b=AXIS, c=AXIS, v=SPEED)
def test_a_refused_jog_never_changes_the_cell(module, rel, a, b, c, v):
    """Over random jog requests straight to the hosted cell (as the API runs them):
    whenever one is refused (a 4xx: interlock, speed, duration), the cell's state
    is what it was."""
    host = _host()
    params = {"module": module, "delta_mm": [a or 0.0, b or 0.0, c or 0.0] if rel else None,
              "target_mm": None if rel else [a, b, c], "speed_mm_s": v}
    before = host.snapshot()
    try:
        host.execute("jog", params, {"host": "test", "authenticated": False})
    except Exception as err:  # a refusal: a problem of status 4xx, and nothing moved
        assert problem_for(err)["status"] < 500, err
        after = host.snapshot()
        assert after["modules"] == before["modules"] and after["t_s"] == before["t_s"], (params, err)


_HOSTS: dict[str, CellHost] = {}


def _host() -> CellHost:
    """One hosted cell per test process, reset before each example."""
    host = _HOSTS.get("h")
    if host is None:
        host = _HOSTS["h"] = CellHost(EventBus(history=64), ScenarioRegistry(SCENARIO_DIR), None)
    host.reset_cell("paper-1993", 7)
    return host


# ---- 4: speeds and durations have bounds -------------------------------------------------------------
@pytest.mark.parametrize("speed", [1e-6, 1e-300, 0.0, -1.0])
async def test_a_speed_below_the_floor_is_a_422_at_the_door(client, problem, speed):
    body = problem(await client.post("/api/modules/gripper/jog", json={"dx_mm": 1, "speed_mm_s": speed}), 422)
    assert "speed_mm_s" in body["detail"]


async def test_a_jog_planned_longer_than_the_limit_is_refused_and_moves_nothing(app_with, problem):
    async with app_with(max_motion_s=60.0) as c:
        before = (await c.get("/api/cell")).json()
        body = problem(await c.post("/api/modules/gripper/jog", json={"dx_mm": 10, "speed_mm_s": 0.1}), 422)
        assert "beyond the limit of 60 s" in body["detail"]
        after = (await c.get("/api/cell")).json()
        assert after["modules"] == before["modules"] and after["t_s"] == before["t_s"]
        assert (await c.post("/api/modules/gripper/jog", json={"dx_mm": 10, "speed_mm_s": 1.0})).status_code == 200
    spec = (await _openapi(app_with))["components"]["schemas"]["JogRequest"]["properties"]["speed_mm_s"]
    assert any(alt.get("minimum") == 0.01 for alt in spec.get("anyOf", [spec]))


async def _openapi(app_with) -> dict:
    async with app_with() as c:
        return (await c.get("/openapi.json")).json()


# ---- 8: an e-stop landing while a command begins is kept --------------------------------------------
def test_an_estop_while_a_command_begins_is_not_lost(monkeypatch):
    """The delay the issue injected: 20 ms between the host reading the e-stop and
    the pacer clearing old stops. An e-stop that lands in it must stop the jog."""
    host = CellHost(EventBus(history=64), ScenarioRegistry(SCENARIO_DIR), 50.0)  # paced: 50x real time
    host.reset_cell("paper-1993", 7)
    inside = threading.Event()
    clear = host.pacer._stop.clear

    def slow_clear():
        inside.set()
        time.sleep(0.02)
        clear()

    monkeypatch.setattr(host.pacer._stop, "clear", slow_clear)
    result: dict = {}

    def jog():
        try:
            result["ok"] = host.execute("jog", {"module": "gripper", "delta_mm": [100.0, 0.0, 0.0], "target_mm": None,
                                                "speed_mm_s": 100.0}, {"host": "test", "authenticated": False})
        except Exception as err:  # noqa: BLE001 - the stop is what we expect
            result["err"] = err

    x0 = float(host.cell.state.r[0, 0, 0])
    t = threading.Thread(target=jog)
    t.start()
    assert inside.wait(5)
    host.engage_estop()
    t.join(10)
    assert "err" in result and isinstance(result["err"], EstopEngaged), result
    assert float(host.cell.state.r[0, 0, 0]) < x0 + 99.0  # cut short, not the whole 100 mm


# ---- 9: recovery after an e-stop mid-cycle --------------------------------------------------------
def test_recover_after_an_estop_mid_cycle_and_jobs_refused_at_the_door():
    """An e-stop while the gripper carries the peg leaves it in the fingers: later
    insertions are refused at the door (409, before a job exists) with where
    things stand, and recover clears the cell so that the next one runs."""
    from server.errors import problem_for

    host = CellHost(EventBus(history=10_000), ScenarioRegistry(SCENARIO_DIR), None)
    host.reset_cell("paper-1993", 7)
    caller = {"host": "test", "authenticated": False}
    host.execute("calibrate", {"module": "gripper", "points_per_beam": None}, caller)
    host.execute("localize_sniffer", {}, caller)
    stop_at = host.cell.t_s + 4.0  # in the cycle, the peg picked and on its way

    class StopAt:
        def until(self, t_s):
            if t_s > stop_at:
                host.engage_estop()
            return host.pacer.until(t_s)

    host.cell.ex.pacer = StopAt()
    with pytest.raises(EstopEngaged) as err:
        host.execute("insert", {"hole": 1}, caller)
    assert "gripper at (" in str(err.value) and "holding a peg" in str(err.value)
    host.cell.ex.pacer = host.pacer
    refused = problem_for(_refusal(lambda: host.precheck_insert(1, idle=True)))
    assert refused["status"] == 409 and "e-stop is engaged" in refused["detail"]
    host.release_estop()
    refused = problem_for(_refusal(lambda: host.precheck_insert(1, idle=True)))
    assert refused["status"] == 409 and "already holds a peg" in refused["detail"]
    rep = host.execute("recover", {"home": True}, caller)
    assert "put the peg back in the bin" in rep["did"] and "homed both modules" in rep["did"]
    host.precheck_insert(1, idle=True)
    assert host.execute("insert", {"hole": 1}, caller)["outcome"]["attempted"]


def _refusal(fn) -> Exception:
    try:
        fn()
    except Exception as err:  # noqa: BLE001
        return err
    raise AssertionError("not refused")


async def test_recover_over_http(client):
    r = await client.post("/api/cell/recover", json={"home": True})
    assert r.status_code == 200 and r.json()["did"] == ["homed both modules"]


# ---- 5 and 6: campaigns that stop when asked, a queue with a bound ------------------------------------
CAMPAIGN = {"scenario": "paper-1993", "trials": 200_000, "set": {"rows": []}}


async def test_a_running_campaign_stops_within_a_second_of_its_delete(app_with, job_done):
    async with app_with(max_campaign_trials=1_000_000) as c:
        loc = (await c.post("/api/campaigns", json=CAMPAIGN)).headers["location"]
        await job_done(c, loc, until=lambda j: j["status"] == "running")
        t0 = time.monotonic()
        r = await c.delete(loc)
        took = time.monotonic() - t0
        assert r.status_code == 200 and r.json()["status"] == "cancelled", r.text
        assert took < 1.0, took


async def test_the_queue_is_bounded_and_delete_all_cancels_everything(app_with, problem):
    async with app_with(max_queued_jobs=2, max_campaign_trials=1_000_000) as c:
        for _ in range(2):
            assert (await c.post("/api/campaigns", json=CAMPAIGN)).status_code == 202
        r = await c.post("/api/campaigns", json=CAMPAIGN)
        body = problem(r, 429, "too-many-jobs")
        assert int(r.headers["retry-after"]) > 0 and "DELETE /api/jobs" in body["detail"]
        r = await c.delete("/api/jobs")
        assert r.status_code == 200 and [j["status"] for j in r.json()["jobs"]] == ["cancelled", "cancelled"]
        assert (await c.post("/api/campaigns", json={**CAMPAIGN, "trials": 10})).status_code == 202


async def test_finished_jobs_expire(app_with, job_done, problem):
    async with app_with(job_ttl_s=0.2) as c:
        loc = (await c.post("/api/campaigns", json={**CAMPAIGN, "trials": 10})).headers["location"]
        await job_done(c, loc)
        await _sleep(0.3)
        problem(await c.get(loc), 404, "not-found")
        assert (await c.get("/api/jobs")).json()["jobs"] == []


async def _sleep(s: float) -> None:
    import asyncio
    await asyncio.sleep(s)


# ---- 11: recordings as an audit trail ---------------------------------------------------------------
def test_verify_fails_on_a_corrupt_middle_line(tmp_path):
    from pathlib import Path

    from server.sessions.verify import verify

    golden = Path(__file__).resolve().parents[1] / "golden" / "insert.jsonl"
    lines = golden.read_bytes().split(b"\n")
    lines[len(lines) // 2] = b'{"type": "motion", "t_s": 1.0, garbage'
    bad = tmp_path / "bad.jsonl"
    bad.write_bytes(b"\n".join(lines))
    v = verify(bad)
    assert not v.ok and "damaged" in v.diffs[0]


async def test_session_events_stop_at_a_damaged_line(app_with, tmp_path):
    from pathlib import Path

    golden = Path(__file__).resolve().parents[1] / "golden" / "insert.jsonl"
    async with app_with(data_dir=tmp_path) as c:
        lines = golden.read_bytes().split(b"\n")
        lines[5] = b"not json"
        (tmp_path / "recordings" / "bad.jsonl").write_bytes(b"\n".join(lines))
        r = await c.get("/api/sessions/bad/events")
        assert r.status_code == 200 and r.headers["x-workcell-damaged-line"] == "6"
        assert len(r.text.splitlines()) == 5 and b"not json" not in r.content


async def test_refused_commands_are_on_the_stream(client):
    """A command refused at the door (the cell busy, an insertion that cannot start)
    is an event of its own, so the recording keeps it."""
    r = await client.post("/api/insertions", json={"hole": 1})  # not calibrated: refused at the door
    assert r.status_code == 409
    hist = (await client.get("/api/events/history")).json()["events"]
    ref = [e for e in hist if e["type"] == "refused"]
    assert ref and ref[0]["command"] == "insert" and ref[0]["problem"]["status"] == 409


# ---- 12: the small ones -------------------------------------------------------------------------------
async def test_head_answers_as_get_without_a_body_and_405_names_every_method(client, problem):
    r = await client.head("/api/cell")
    assert r.status_code == 200 and r.content == b"" and r.headers["content-type"].startswith("application/json")
    body = problem(await client.put("/api/estop"), 405)
    assert body["status"] == 405
    r = await client.put("/api/estop")
    assert r.headers["allow"] == "GET, HEAD, POST"
    r = await client.head("/api/modules/gripper/jog")
    assert r.status_code == 405 and r.headers["allow"] == "POST"


async def test_scenario_errors_do_not_show_where_the_server_keeps_its_files(client, problem):
    r = await client.post("/api/campaigns", json={"scenario": "paper-1993", "set": {"hole.clearance_um": -1}})
    body = problem(r, 422)
    assert "/scenarios/" not in body["detail"] and "paper-1993" in body["detail"]


# ---- 5: one request cannot take the machine ---------------------------------------------------------
@pytest.mark.parametrize("over,word", [
    ({"strategy.spiral_step_mm": 3e-6}, "spiral_step_mm"), ({"strategy.spiral_step_mm": 1e-12}, "spiral_step_mm"),
    ({"strategy.spiral_max_radius_mm": 100.0, "strategy.spiral_step_mm": 0.01}, "vertices"),
    ({"hole.clearance_um": True}, "not true/false")])
async def test_a_campaign_that_would_size_arrays_without_bound_is_a_422(client, problem, over, word):
    r = await client.post("/api/campaigns", json={"scenario": "paper-1993", "trials": 1,
                                                  "set": {**over, "rows": []}})
    assert word in problem(r, 422)["detail"]


async def test_a_chunked_body_beyond_the_limit_is_refused_as_it_comes(app_with, problem):
    """Without a Content-Length the guard counts the body as it arrives."""
    async with app_with(max_body_bytes=4096) as c:
        async def chunks():
            yield b'{"dx_mm": 1.0, "pad": "'
            for _ in range(10):
                yield b"x" * 1000
            yield b'"}'
        problem(await c.post("/api/modules/gripper/jog", content=chunks(),
                             headers={"Content-Type": "application/json"}), 413, "body-too-large")


async def test_the_viewer_page_connects_only_to_this_server_s_viewers(client):
    """GET /viewer/ is viser's page on the console's origin: a link that points it at a
    foreign viser server (whose HTML would run with this origin) is refused."""
    for bad in ("ws://evil.example:8080", "ws://127.0.0.1:1", "http://127.0.0.1:8080"):
        r = await client.get("/viewer/", params={"websocket": bad})
        assert r.status_code == 422, (bad, r.status_code)
        assert r.headers["content-type"].startswith("application/problem+json")
        assert "not one of this server's 3D viewers" in r.json()["detail"]
    assert (await client.get("/viewer/")).status_code == 422  # no websocket at all


async def test_the_viewer_page_opens_this_server_s_own_viewer_and_nothing_beside_it(app_with):
    """With the real 3D viewer running: its own port is served (the CSP names it), the
    same port on a foreign host is not, nor a parameter viser's page does not take."""
    pytest.importorskip("server.view")
    async with app_with(viewer=True, viewer_port=0) as c:
        port = urlsplit((await c.get("/api/health")).json()["viewer_url"]).port
        ok = await c.get("/viewer/", params={"websocket": f"ws://127.0.0.1:{port}"})
        assert ok.status_code == 200 and f"ws://127.0.0.1:{port}" in ok.headers["content-security-policy"]
        six = await c.get("/viewer/", params={"websocket": f"ws://[::1]:{port}"})  # loopback, IPv6
        assert six.status_code == 200 and f"ws://[::1]:{port}" in six.headers["content-security-policy"]
        for bad in ({"websocket": f"ws://evil.example:{port}"}, {"websocket": f"ws://127.0.0.1:{port}", "x": "1"}):
            r = await c.get("/viewer/", params=bad)
            assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json"), bad
