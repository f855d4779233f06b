"""Jobs: insertions and campaigns (202 + Location), status and progress,
cancelling queued and running jobs, and one command at a time."""

from __future__ import annotations

import io
import json
import time
from contextlib import redirect_stdout

import pytest

from server.settings import SCENARIO_DIR
from twin import cli
from twin.campaign import run_campaign
from twin.scenario import load

pytestmark = pytest.mark.anyio
SLOW = 20.0  # simulated s per wall s: an insertion cycle lasts about a second


async def submit(client, path, body):
    r = await client.post(path, json=body)
    assert r.status_code == 202, r.text
    assert r.headers["location"] == f"/api/jobs/{r.json()['job_id']}"
    return r.headers["location"], r.json()


async def test_insertion_job(client, job_done):
    assert (await client.post("/api/calibration/beams")).status_code == 200
    loc, job = await submit(client, "/api/insertions", {"hole": 1})
    assert job["kind"] == "insertion" and job["status"] in ("queued", "running") and job["params"] == {"hole": 1}
    job = await job_done(client, loc)
    assert job["status"] == "succeeded" and job["error"] is None and job["progress"]["fraction"] == 1.0
    res = job["result"]
    assert res["hole"] == 1 and res["strategy"] == "informed"
    assert set(res["outcome"]) >= {"inserted", "radial_error_um", "margin_um", "clearance_um"}
    assert set(res["cycle_s"]) == {"total", "sniffing", "localization", "transport", "wait"}
    for key in ("hole_estimate", "peg_estimate", "sniffer_estimate", "target"):
        assert {"estimate", "truth", "error_um"} <= set(res[key]), key
    cell = (await client.get("/api/cell")).json()
    assert cell["holes"][1]["filled"] == res["outcome"]["inserted"]
    listed = (await client.get("/api/jobs")).json()["jobs"]
    assert [j["job_id"] for j in listed] == [job["job_id"]]


async def test_insertion_refusals(client, problem):
    body = problem(await client.post("/api/insertions", json={"hole": 1}), 409, "interlock")
    assert "not calibrated" in body["detail"]
    assert (await client.post("/api/calibration/beams")).status_code == 200
    problem(await client.post("/api/insertions", json={"hole": 3}), 404, "not-found")
    problem(await client.post("/api/insertions", json={"hole": 1, "peg": "pocket"}), 422)
    problem(await client.post("/api/insertions", json={"hole": 1, "speed": 3}), 422)
    assert (await client.post("/api/modules/gripper/pick")).status_code == 200
    body = problem(await client.post("/api/insertions", json={"hole": 1}), 409, "interlock")
    assert "put it back" in body["detail"]


async def test_filled_hole_is_refused(client, problem, job_done):
    assert (await client.post("/api/calibration/beams")).status_code == 200
    loc, _ = await submit(client, "/api/insertions", {"hole": 0})
    assert (await job_done(client, loc))["result"]["outcome"]["inserted"]
    body = problem(await client.post("/api/insertions", json={"hole": 0}), 409, "interlock")
    assert "already filled" in body["detail"]


async def test_baseline_needs_no_calibration(app_with, job_done):
    async with app_with(scenario="baseline-no-sensing") as c:
        loc, _ = await submit(c, "/api/insertions", {"hole": 2})
        job = await job_done(c, loc)
        assert job["status"] == "succeeded" and job["result"]["strategy"] == "baseline"


async def test_one_command_at_a_time(app_with, problem, job_done):
    async with app_with(time_scale=SLOW) as c:
        assert (await c.post("/api/calibration/beams")).status_code == 200
        loc1, j1 = await submit(c, "/api/insertions", {"hole": 0})
        loc2, j2 = await submit(c, "/api/insertions", {"hole": 1})  # waits in line
        await job_done(c, loc1, until=lambda j: j["status"] == "running")
        body = problem(await c.post("/api/modules/gripper/jog", json={"dx_mm": 1}), 409, "cell-busy")
        assert j1["job_id"] in body["detail"]
        problem(await c.post("/api/cell/reset"), 409, "cell-busy")
        assert (await c.get("/api/health")).json()["busy"].startswith(f"job {j1['job_id']}")
        t0 = time.monotonic()  # the state is readable between motions while the job plays
        state = (await c.get("/api/cell")).json()
        assert time.monotonic() - t0 < 1.0 and state["busy"].startswith("job ")
        # the queued one is cancelled before it starts
        r = await c.delete(loc2)
        assert r.status_code == 200 and r.json()["status"] == "cancelled" and r.json()["started_at"] is None
        assert "before it started" in r.json()["error"]["detail"]
        problem(await c.delete(loc2), 409, "job-finished")
        assert (await job_done(c, loc1))["status"] == "succeeded"
        assert (await c.get(loc2)).json()["status"] == "cancelled"
        hist = (await c.get("/api/events/history", params={"limit": 100000})).json()["events"]
        ran = [e["job_id"] for e in hist if e["type"] == "command" and e["command"] == "insert"]
        assert ran == [j1["job_id"]]  # the cancelled job never ran a command


async def test_cancel_a_running_insertion(app_with, problem, job_done):
    async with app_with(time_scale=SLOW) as c:
        assert (await c.post("/api/calibration/beams")).status_code == 200
        loc, job = await submit(c, "/api/insertions", {"hole": 2})
        await job_done(c, loc, until=lambda j: j["progress"].get("events", 0) >= 5)
        r = await c.delete(loc)
        assert r.status_code == 200
        job = r.json()
        assert job["status"] == "cancelled" and job["error"]["type"] == "/problems/cancelled"
        assert "cancelled while running" in job["error"]["detail"]
        state = (await c.get("/api/cell")).json()
        assert state["estop"]["engaged"] is False and state["busy"] is None
        assert (await c.post("/api/modules/sniffer/jog", json={"dz_mm": 0})).status_code == 200


async def test_jobs_are_numbered_by_kind_for_every_tab_to_name_alike(client, job_done):
    first = (await client.post("/api/campaigns", json={"scenario": "paper-1993", "trials": 5})).json()
    second = (await client.post("/api/campaigns", json={"scenario": "paper-1993", "trials": 5})).json()
    assert (first["number"], second["number"]) == (1, 2)
    await job_done(client, second["location"])
    listed = {j["job_id"]: j["number"] for j in (await client.get("/api/jobs")).json()["jobs"]}
    assert listed[first["job_id"]] == 1 and listed[second["job_id"]] == 2
    hist = (await client.get("/api/events/history", params={"limit": 100000})).json()["events"]
    assert {e["number"] for e in hist if e["type"] == "job" and e["job_id"] == second["job_id"]} == {2}


async def test_job_not_found(client, problem):
    problem(await client.get("/api/jobs/nope"), 404, "not-found")
    problem(await client.delete("/api/jobs/nope"), 404, "not-found")
    body = problem(await client.get("/api/jobs/" + "x" * 5000), 404, "not-found")  # not echoed back whole
    assert "'xxx" in body["detail"] and len(body["detail"]) < 200 and len(body["name"]) == 80


def test_an_unknown_name_lists_so_many_valid_ones():
    from twin.errors import UnknownName

    err = UnknownName("session", "nope", [f"s{i}" for i in range(120)])
    assert len(err.valid) == UnknownName.LISTED and str(err).endswith("s49 (and 70 more)")


def cli_json(*args: str) -> dict:
    out = io.StringIO()
    with redirect_stdout(out):
        assert cli.main(["run", *args, "--json", "--no-progress"]) == 0
    return json.loads(out.getvalue())


async def test_campaign_result_is_what_workcell_run_prints(client, job_done):
    loc, job = await submit(client, "/api/campaigns", {"scenario": "paper-1993", "trials": 12, "seed": 5,
                                                        "set": {"hole.clearance_um": 30}})
    assert job["kind"] == "campaign" and job["params"]["trials"] == 12
    # the cell is free while a campaign runs
    assert (await client.post("/api/modules/gripper/jog", json={"dx_mm": 1})).status_code == 200
    job = await job_done(client, loc)
    assert job["status"] == "succeeded" and job["progress"]["fraction"] == 1.0
    assert job["result"] == cli_json("paper-1993", "--trials", "12", "--seed", "5", "--set", "hole.clearance_um=30")
    direct = run_campaign(load(SCENARIO_DIR / "paper-1993.toml", {"hole.clearance_um": 30}), trials=12, seed=5)
    assert job["result"] == json.loads(json.dumps(direct))


async def test_a_campaign_job_runs_in_worker_processes_and_none_of_it_in_the_server_s(app_with, job_done,
                                                                                       monkeypatch):
    """A campaign job's chunks run in worker processes (forked from the fork server,
    which imported the twin on its own): the server's process runs no trial of it,
    so the API and the 3D view keep their time. Here its trial_batch fails, and the
    job still succeeds, with the result of the same campaign run in one process."""
    import twin.campaign

    alone = json.loads(json.dumps(run_campaign(load(SCENARIO_DIR / "paper-1993.toml"), trials=3000, seed=8)))

    def not_here(*args, **kw):
        raise AssertionError("a chunk of the campaign ran in the server's process")
    monkeypatch.setattr(twin.campaign, "trial_batch", not_here)
    async with app_with(campaign_processes=2) as c:
        loc, _ = await submit(c, "/api/campaigns", {"scenario": "paper-1993", "trials": 3000, "seed": 8})
        job = await job_done(c, loc, timeout_s=60)
    assert job["status"] == "succeeded", job["error"]
    assert job["result"] == alone
    assert job["progress"]["done_trials"] == job["progress"]["total_trials"] == 9000


async def test_campaign_defaults_come_from_the_scenario(client, job_done):
    loc, job = await submit(client, "/api/campaigns", {"scenario": "baseline-no-sensing", "trials": 5})
    sc = load(SCENARIO_DIR / "baseline-no-sensing.toml")
    assert job["params"]["seed"] == sc.campaign.seed
    assert (await job_done(client, loc))["result"]["seed"] == sc.campaign.seed


@pytest.mark.parametrize("body, status, kind", [
    ({"scenario": "nope"}, 404, "not-found"),
    ({"scenario": "paper-1993", "set": {"hole.nope": 1}}, 422, "invalid-scenario"),
    ({"scenario": "paper-1993", "set": {"hole.clearance_um": -1}}, 422, "invalid-scenario"),
    ({"scenario": "paper-1993", "set": {"not a path": 1}}, 422, "validation-error"),
    ({"scenario": "paper-1993", "set": {"hole.clearance_um": {"a": 1}}}, 422, "validation-error"),
    ({"scenario": "paper-1993", "trials": 0}, 422, "validation-error"),
    ({"scenario": "paper-1993", "trials": 10**9}, 422, "validation-error"),
    ({"scenario": "paper-1993", "seed": -2}, 422, "validation-error"),
    ({"trials": 5}, 422, "validation-error"),
    ({"scenario": "paper-1993", "trials": 5, "extra": 1}, 422, "validation-error"),
])
async def test_campaign_errors(client, problem, body, status, kind):
    problem(await client.post("/api/campaigns", json=body), status, kind)


async def test_campaign_above_the_server_limit(app_with, problem):
    async with app_with(max_campaign_trials=10) as c:
        body = problem(await c.post("/api/campaigns", json={"scenario": "paper-1993"}), 422, "invalid-request")
        assert "more than this server runs" in body["detail"]


async def test_campaign_nan_override(client, problem):
    r = await client.post("/api/campaigns", content=b'{"scenario": "paper-1993", "set": {"hole.clearance_um": NaN}}',
                          headers={"content-type": "application/json"})
    problem(r, 422, "validation-error")


async def test_cancel_a_running_campaign(client, job_done):
    loc, _ = await submit(client, "/api/campaigns", {"scenario": "paper-1993", "trials": 3000, "seed": 1})
    await job_done(client, loc, until=lambda j: (j["progress"].get("done_trials") or 0) >= 3000)
    r = await client.delete(loc)
    assert r.status_code in (200, 202)
    job = await job_done(client, loc)
    assert job["status"] == "cancelled" and job["result"] is None
    assert job["progress"]["done_trials"] < job["progress"]["total_trials"] == 9000
    assert "campaign cancelled" in job["error"]["detail"]


async def test_a_sweep_job_writes_its_files(client, job_done):
    r = await client.post("/api/sweeps", json={"scenario": "paper-1993", "trials": 40,
                                               "vary": ["hole.clearance_um=15,30"]})
    assert r.status_code == 202, r.text
    job = await job_done(client, r.headers["location"])
    assert job["status"] == "succeeded" and job["kind"] == "sweep", job
    res = job["result"]
    assert [p["settings"]["hole.clearance_um"] for p in res["points"]] == [15, 30]
    png = await client.get(res["files"]["png"])
    assert png.status_code == 200 and png.headers["content-type"] == "image/png" and png.content[:4] == b"\x89PNG"
    assert (await client.get(res["files"]["csv"])).text.startswith("hole.clearance_um,success_rate")


async def test_a_sweep_with_a_bad_axis_is_refused_at_the_door(client, problem):
    problem(await client.post("/api/sweeps", json={"scenario": "paper-1993", "vary": ["hole.clearance_um"]}), 422)
    problem(await client.post("/api/sweeps", json={"scenario": "paper-1993", "vary": []}), 422)
    # every point is checked before the job is queued (as a campaign's `set` is): 422, not a failed job
    for vary, says in ((["hole.nosuch=1,2"], "unknown parameter 'hole.nosuch'"),
                       (["hole.clearance_um=-1,2"], "greater than 0")):
        r = await client.post("/api/sweeps", json={"scenario": "paper-1993", "vary": vary})
        assert says in problem(r, 422)["detail"]
    jobs = (await client.get("/api/jobs")).json()
    assert not [j for j in (jobs["jobs"] if isinstance(jobs, dict) else jobs) if j["kind"] == "sweep"]


async def test_the_job_listing_is_paged_newest_first_without_results(client, job_done, problem):
    """GET /api/jobs: summaries (no result bodies), newest first, `limit` at a time,
    `next_cursor` on to the older ones, `kind` to pick; a bad cursor is a 422."""
    made = []
    for _ in range(5):
        made.append((await client.post("/api/campaigns", json={"scenario": "paper-1993", "trials": 1})).json())
    for j in made:
        await job_done(client, j["location"])
    ids, cursor, pages = [], None, 0
    while True:
        page = (await client.get("/api/jobs", params={"limit": 2, **({"cursor": cursor} if cursor else {})})).json()
        assert len(page["jobs"]) <= 2
        for j in page["jobs"]:
            assert "result" not in j and j["has_result"] is True and j["status"] == "succeeded"
        ids += [j["job_id"] for j in page["jobs"]]
        pages += 1
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert ids == [j["job_id"] for j in reversed(made)] and pages == 3
    full = (await client.get(made[0]["location"])).json()
    assert full["result"]["rows"][0]["attempted"] == 1
    assert (await client.get("/api/jobs", params={"kind": "insertion"})).json() == {"jobs": [], "next_cursor": None}
    problem(await client.get("/api/jobs", params={"cursor": "abc"}), 422)
    problem(await client.get("/api/jobs", params={"limit": 501}), 422)


async def test_the_insertion_listing_is_paged_oldest_first(client, job_done, problem):
    assert (await client.post("/api/calibration/beams")).status_code == 200
    for hole in (0, 1, 2):
        r = await client.post("/api/insertions", json={"hole": hole})
        await job_done(client, r.headers["location"])
    first = (await client.get("/api/insertions", params={"limit": 2})).json()
    assert [i["hole"] for i in first["insertions"]] == [0, 1] and first["next_cursor"]
    rest = (await client.get("/api/insertions", params={"limit": 2, "cursor": first["next_cursor"]})).json()
    assert [i["hole"] for i in rest["insertions"]] == [2] and rest["next_cursor"] is None
    assert len((await client.get("/api/insertions")).json()["insertions"]) == 3
    problem(await client.get("/api/insertions", params={"cursor": "-1"}), 422)
