"""The e-stop: engaged at any moment (also in the middle of a paced insertion),
it cuts the running motion where it is, refuses motion until released, and
leaves the cell consistent."""

from __future__ import annotations

import math
import time

import pytest

pytestmark = pytest.mark.anyio
SLOW = 10.0


async def test_engage_refuse_release(client, problem):
    assert (await client.get("/api/estop")).json() == {"engaged": False, "cancelled_jobs": []}
    r = await client.post("/api/estop")
    assert r.status_code == 200 and r.json()["engaged"] is True
    assert (await client.get("/api/health")).json()["estop_engaged"] is True
    body = problem(await client.post("/api/modules/gripper/jog", json={"dx_mm": 5}), 409, "estop")
    assert "release" in body["detail"]
    problem(await client.post("/api/calibration/beams"), 409, "estop")
    problem(await client.post("/api/localize/sniffer"), 409, "estop")
    problem(await client.post("/api/insertions", json={"hole": 0}), 409, "estop")
    assert (await client.post("/api/estop")).status_code == 200  # engaging twice is fine
    assert (await client.post("/api/estop/release")).json()["engaged"] is False
    r = await client.post("/api/modules/gripper/jog", json={"dx_mm": 5})
    assert r.status_code == 200 and r.json()["reported_mm"]["x"] == 405.0


def finite(obj) -> bool:
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(finite(v) for v in obj.values())
    if isinstance(obj, list):
        return all(finite(v) for v in obj)
    return True


async def test_estop_in_the_middle_of_an_insertion(app_with, problem, job_done):
    async with app_with(time_scale=SLOW) as c:
        assert (await c.post("/api/calibration/beams")).status_code == 200
        r = await c.post("/api/insertions", json={"hole": 1})
        loc = r.headers["location"]
        queued = (await c.post("/api/insertions", json={"hole": 2})).json()
        # wait until the job is in a motion (the pacer is sleeping through it)
        await job_done(c, loc, until=lambda j: j["progress"].get("events", 0) >= 8
                       and j["progress"].get("last_event") == "motion")
        t0 = time.monotonic()
        r = await c.post("/api/estop")
        assert queued["job_id"] in r.json()["cancelled_jobs"]
        job = await job_done(c, loc, timeout_s=2.0)
        assert time.monotonic() - t0 < 1.0  # stopped at once, not seconds later at the end of the cycle
        assert job["status"] == "failed" and job["error"]["type"] == "/problems/estop"
        assert "e-stop" in job["error"]["detail"] and "stopped at t =" in job["error"]["detail"]
        assert (await c.get(f"/api/jobs/{queued['job_id']}")).json()["status"] == "cancelled"

        hist = (await c.get("/api/events/history", params={"limit": 100000})).json()["events"]
        stops = [e for e in hist if e["type"] == "estop_stop"]
        assert len(stops) == 1
        stop = stops[0]
        motion = [e for e in hist if e["type"] == "motion" and e["seq"] < stop["seq"]][-1]
        assert motion["module"] == stop["module"]
        assert stop["t_s"] <= motion["t_s"] + motion["duration_s"] + 1e-9
        end = motion["t_s"] + motion["duration_s"]
        if stop["at_mm"] == pytest.approx(motion["planned_to_mm"], abs=1e-9):
            assert stop["t_s"] == pytest.approx(end, abs=1e-9)  # it landed as the motion ended
        else:
            assert stop["t_s"] < end  # the motion was cut short where the stop landed
        if stop["t_s"] <= motion["t_s"]:  # it landed in the settle before the motion: nothing moved
            assert stop["at_mm"] == pytest.approx(motion["from_mm"], abs=1e-9)
        assert [e["type"] for e in hist if e["seq"] > stop["seq"]][:1] == ["error"]

        state = (await c.get("/api/cell")).json()  # consistent: where the stop left it
        assert finite(state)
        xyz = state["modules"][stop["module"]]["reported_mm"]
        assert [xyz["x"], xyz["y"], xyz["z"]] == pytest.approx(stop["at_mm"], abs=1e-6)
        assert state["estop"]["engaged"] and state["busy"] is None

        problem(await c.post("/api/modules/gripper/jog", json={"dz_mm": 1}), 409, "estop")
        assert (await c.post("/api/estop/release")).status_code == 200
        # after the release the operator recovers: rise, put back what is held, insert again
        for module in ("gripper", "sniffer"):
            assert (await c.post(f"/api/modules/{module}/jog", json={"z_mm": 80})).status_code == 200
        if state["parts"]["holding"] != "none":
            assert (await c.post("/api/modules/gripper/put-back")).status_code == 200
        await c.post("/api/cell/reset")
        assert (await c.post("/api/calibration/beams")).status_code == 200


@pytest.mark.parametrize("stop", ["estop", "cancel_all"])
async def test_no_queued_job_starts_once_the_estop_or_cancel_all_is_in(app_with, job_done, stop):
    """Eleven insertions wait behind a running one. The e-stop, or DELETE /api/jobs,
    cancels every one of them, and none starts: cutting the running job frees the
    cell, and the next in line used to start before it was reached (6 of 7 started
    under the e-stop and failed on it; under DELETE one began to move the cell),
    as soon as publishing an event gave the cell's worker a moment."""
    async with app_with(time_scale=SLOW) as c:
        assert (await c.post("/api/calibration/beams")).status_code == 200
        first = (await c.post("/api/insertions", json={"hole": 1})).headers["location"]
        waiting = [(await c.post("/api/insertions", json={"hole": 2})).json()["job_id"] for _ in range(11)]
        await job_done(c, first, until=lambda j: j["progress"].get("last_event") == "motion")
        # a consumer slow to take each event (a recorder on a slow disk): the cell's worker runs meanwhile
        c.app.state.bus.subscribe(lambda ev: time.sleep(0.02) if ev["type"] in ("command", "job", "estop") else None)
        r = await (c.post("/api/estop") if stop == "estop" else c.delete("/api/jobs"))
        said = r.json()["cancelled_jobs"] if stop == "estop" else [j["job_id"] for j in r.json()["jobs"]]
        assert set(waiting) <= set(said)
        await job_done(c, first, timeout_s=5.0)
        for job_id in waiting:
            job = (await c.get(f"/api/jobs/{job_id}")).json()
            assert job["status"] == "cancelled" and job["started_at"] is None, job
            assert "before it started" in job["error"]["detail"]
        hist = (await c.get("/api/events/history", params={"limit": 100000})).json()["events"]
        assert not [e for e in hist if e["type"] == "command" and e.get("job_id") in waiting]
        ran = first.rsplit("/", 1)[1]  # the running job's end: after it, nothing moved
        first_end = next(e["seq"] for e in hist if e["type"] == "job" and e["job_id"] == ran
                         and e["status"] in ("failed", "cancelled"))
        assert not [e for e in hist if e["type"] == "motion" and e["seq"] > first_end]
        await c.post("/api/estop/release")


async def test_estop_during_a_paced_jog(app_with, problem):
    async with app_with(time_scale=1.0) as c:
        import asyncio
        task = asyncio.create_task(c.post("/api/modules/gripper/jog", json={"dy_mm": 300, "speed_mm_s": 100}))
        await asyncio.sleep(0.3)  # the 3 s move is under way
        await c.post("/api/estop")
        body = problem(await asyncio.wait_for(task, 1.0), 409, "estop")
        assert "stopped at t =" in body["detail"]
        y = (await c.get("/api/cell")).json()["modules"]["gripper"]["reported_mm"]["y"]
        assert 230.0 < y < 300.0  # it stopped part of the way


async def test_campaigns_are_not_stopped(client, job_done):
    r = await client.post("/api/campaigns", json={"scenario": "paper-1993", "trials": 5})
    await client.post("/api/estop")
    job = await job_done(client, r.headers["location"])
    assert job["status"] == "succeeded"


async def test_a_sweep_is_not_a_cell_job_the_estop_or_its_cancel_touch_the_cell(app_with, job_done):
    """A sweep, like a campaign, runs without the cell: a queued one outlives the
    e-stop, and cancelling a running one does not cut the cell's motion (a paced
    jog under way goes on to its end)."""
    import asyncio

    async with app_with(time_scale=1.0, campaign_workers=1, max_campaign_trials=1_000_000) as c:
        sweep = {"scenario": "paper-1993", "trials": 200_000, "vary": ["hole.clearance_um=20,30"]}
        running = (await c.post("/api/sweeps", json=sweep)).headers["location"]
        queued = (await c.post("/api/sweeps", json=sweep)).headers["location"]
        await job_done(c, running, until=lambda j: j["status"] == "running")
        assert (await c.post("/api/estop")).status_code == 200
        assert (await c.get(queued)).json()["status"] == "queued"
        assert (await c.post("/api/estop/release")).status_code == 200
        jog = asyncio.create_task(c.post("/api/modules/gripper/jog", json={"dy_mm": 100, "speed_mm_s": 100}))
        await asyncio.sleep(0.3)  # the 1 s move is under way
        assert (await c.delete(running)).status_code == 200
        r = await asyncio.wait_for(jog, 5.0)
        assert r.status_code == 200, r.text
        assert r.json()["reported_mm"]["y"] == pytest.approx(330.0)
        assert (await c.delete(queued)).status_code == 200


async def test_recovery_stopped_is_decided_at_the_stop_not_by_who_reads_it(client):
    """`recovery.stopped` says a stop left the cell part way. An e-stop on an idle
    cell with both tools up leaves nothing: a jog that lowers a tool afterwards is
    no cycle left part way, whether or not anyone read the cell in between. A stop
    with a tool down does leave one, until a command leaves nothing."""
    async def recovery():
        return (await client.get("/api/cell")).json()["recovery"]

    await client.post("/api/estop")  # idle, tools up: nothing left (and nobody reads the cell)
    await client.post("/api/estop/release")
    assert (await client.post("/api/modules/gripper/jog", json={"dz_mm": -40})).status_code == 200
    assert (await recovery()) == {"lowered": ["gripper"], "holding": "none", "needed": True, "stopped": False}
    await client.post("/api/estop")  # now with the gripper down: that is left part way
    await client.post("/api/estop/release")
    assert (await recovery())["stopped"] is True
    assert (await client.post("/api/modules/gripper/jog", json={"dz_mm": 40})).status_code == 200
    assert (await recovery())["stopped"] is False  # nothing left: the stop is behind the cell
    assert (await client.post("/api/modules/gripper/jog", json={"dz_mm": -40})).status_code == 200
    assert (await recovery())["stopped"] is False
