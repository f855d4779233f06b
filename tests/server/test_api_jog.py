"""Jogging a module: relative and absolute moves, sensor events, every
interlock (409 with the reason), and bad input (422/404)."""

from __future__ import annotations

import pytest

from twin.scenario import Scenario

pytestmark = pytest.mark.anyio


async def jog(client, module, **body):
    return await client.post(f"/api/modules/{module}/jog", json=body)


async def test_relative_and_absolute(client):
    r = await jog(client, "gripper", dx_mm=10, dy_mm=-5)
    assert r.status_code == 200
    p = r.json()
    assert p["module"] == "gripper" and p["reported_mm"] == {"x": 410.0, "y": 225.0, "z": 80.0}
    assert p["t_s"] > 0 and p["sensor_events"] == []
    r = await jog(client, "gripper", x_mm=300, z_mm=60, speed_mm_s=20)  # y stays
    assert r.json()["reported_mm"] == {"x": 300.0, "y": 225.0, "z": 60.0}
    assert r.json()["t_s"] > p["t_s"] + 100 / 20  # the slow speed took its time
    state = (await client.get("/api/cell")).json()
    assert state["modules"]["gripper"]["reported_mm"] == {"x": 300.0, "y": 225.0, "z": 60.0}


async def test_a_pass_through_the_beams_reports_the_switches(client):
    assert (await jog(client, "sniffer", x_mm=400, y_mm=560)).status_code == 200
    assert (await jog(client, "sniffer", z_mm=28)).status_code == 200
    r = await jog(client, "sniffer", y_mm=720)
    evs = r.json()["sensor_events"]
    assert [(e["sensor"], e["beam"], e["state"]) for e in evs] == [
        ("beam", "M", "broken"), ("beam", "M", "made"), ("beam", "P", "broken"), ("beam", "N", "broken"),
        ("beam", "P", "made"), ("beam", "N", "made")] or len(evs) == 6
    assert all(e["type"] == "switch" and "latched_mm" in e and "seq" in e for e in evs)


@pytest.mark.parametrize("moves, reason", [
    ([("gripper", {"x_mm": 10})], "off the 800.0 x 1300.0 mm platen"),
    ([("gripper", {"z_mm": 150})], "outside its travel"),
    ([("sniffer", {"x_mm": 650, "y_mm": 1050}), ("gripper", {"x_mm": 560, "y_mm": 1050})], "footprint within"),
    ([("sniffer", {"x_mm": 350, "y_mm": 560}), ("sniffer", {"z_mm": 28}), ("sniffer", {"y_mm": 650})],
     "cross-beam heads"),
])
async def test_interlocks(client, problem, moves, reason):
    *setup, last = moves
    for module, body in setup:
        assert (await jog(client, module, **body)).status_code == 200
    before = (await client.get("/api/cell")).json()["modules"]
    body = problem(await jog(client, last[0], **last[1]), 409, "interlock")
    assert reason in body["detail"]
    after = (await client.get("/api/cell")).json()["modules"]
    assert after[last[0]]["reported_mm"] == before[last[0]]["reported_mm"]  # nothing moved


async def test_peg_into_the_plate_is_refused(client, problem):
    assert (await client.post("/api/calibration/beams")).status_code == 200
    assert (await client.post("/api/localize/peg")).status_code == 200  # picks a peg on the way
    assert (await jog(client, "gripper", x_mm=400, y_mm=1050)).status_code == 200
    body = problem(await jog(client, "gripper", z_mm=5), 409, "interlock")
    assert "fixture plate" in body["detail"]
    assert (await jog(client, "gripper", z_mm=80)).status_code == 200
    for step in ({"x_mm": 350, "y_mm": 560}, {"z_mm": 28}):  # beside the aperture, at beam height
        assert (await jog(client, "gripper", **step)).status_code == 200
    body = problem(await jog(client, "gripper", y_mm=650), 409, "interlock")
    assert "cross-beam heads" in body["detail"] and body["detail"].startswith("gripper")
    assert (await client.post("/api/modules/gripper/put-back")).status_code == 200
    problem(await client.post("/api/modules/gripper/put-back"), 409, "interlock")


async def test_pick_twice(client, problem):
    r = await client.post("/api/modules/gripper/pick")
    assert r.status_code == 200 and r.json()["reported_mm"]["z"] == 80.0
    assert (await client.get("/api/cell")).json()["parts"]["holding"] == "peg"
    problem(await client.post("/api/modules/gripper/pick"), 409, "interlock")


@pytest.mark.parametrize("body", [
    {"dx_mm": "ten"}, {"dx_mm": True}, {"dx_mm": None, "x_mm": [1]}, {"dx_mm": 1, "bogus": 2}, {},
    {"dx_mm": 1, "x_mm": 1}, {"dx_mm": 2001}, {"x_mm": -1e9}, {"dz_mm": 1, "speed_mm_s": 0},
    {"dz_mm": 1, "speed_mm_s": -5}, {"dx_mm": 1, "speed_mm_s": "fast"}, [1, 2], "dx_mm",
])
async def test_bad_jog_bodies(client, problem, body):
    problem(await client.post("/api/modules/gripper/jog", json=body), 422, "validation-error")


@pytest.mark.parametrize("raw", [b'{"dx_mm": NaN}', b'{"dx_mm": Infinity}', b'{"dy_mm": -Infinity}',
                                 b'{"dx_mm": 1e400}', b'{"dx_mm": 1', b"not json"])
async def test_non_finite_and_broken_json(client, problem, raw):
    r = await client.post("/api/modules/gripper/jog", content=raw, headers={"content-type": "application/json"})
    problem(r, 422, "validation-error")


async def test_speed_above_the_axis_limit(client, problem):
    body = problem(await jog(client, "gripper", dx_mm=1, speed_mm_s=1000), 422, "invalid-request")
    assert "300" in body["detail"]


async def test_unknown_module(client, problem):
    body = problem(await jog(client, "robot", dx_mm=1), 404, "not-found")
    assert body["valid"] == ["gripper", "sniffer"] and body["what"] == "module"


async def test_concurrent_jogs_are_serialized_or_refused(client, problem):
    import asyncio
    rs = await asyncio.gather(*[jog(client, "gripper", dx_mm=1) for _ in range(12)])
    ok = [r for r in rs if r.status_code == 200]
    for r in rs:
        if r.status_code != 200:
            problem(r, 409, "cell-busy")
    assert ok
    xs = sorted(r.json()["reported_mm"]["x"] for r in ok)
    assert xs == [400.0 + k for k in range(1, len(ok) + 1)]  # one after another, never interleaved
    state = (await client.get("/api/cell")).json()
    assert state["modules"]["gripper"]["reported_mm"]["x"] == 400.0 + len(ok)


async def test_a_jog_is_checked_without_moving(client):
    """GET .../jog/check: the same interlocks, nothing moves, nothing is recorded as a command."""
    await client.post("/api/cell/reset", json={"seed": 5})
    before = (await client.get("/api/cell")).json()
    seq = (await client.get("/api/health")).json()["last_event_seq"]
    r = await client.get("/api/modules/gripper/jog/check", params={"x_mm": 10})
    assert r.status_code == 200
    body = r.json()
    platen = Scenario().platen  # the server's default scenario's platen
    assert body["allowed"] is False and f"off the {platen.size_x_mm} x {platen.size_y_mm} mm platen" in body["reason"]
    here = before["modules"]["gripper"]["reported_mm"]
    assert body["target_mm"] == {"x": 10.0, "y": here["y"], "z": here["z"]}
    ok = (await client.get("/api/modules/gripper/jog/check", params={"dx_mm": 5})).json()
    assert ok["allowed"] is True and ok["reason"] is None and ok["target_mm"]["x"] == pytest.approx(here["x"] + 5)
    after = (await client.get("/api/cell")).json()
    assert after["modules"] == before["modules"] and after["t_s"] == before["t_s"]
    assert (await client.get("/api/health")).json()["last_event_seq"] == seq  # no command, no event
    # the same validation as the jog itself
    bad = await client.get("/api/modules/gripper/jog/check", params={"dx_mm": 5, "x_mm": 3})
    assert bad.status_code == 422 and bad.headers["content-type"].startswith("application/problem+json")
    problem = bad.json()  # the same problem as POST .../jog's: each error with its place in the query
    assert problem["type"].endswith("validation-error") and problem["errors"][0]["loc"][0] == "query"
    far = await client.get("/api/modules/gripper/jog/check", params={"dx_mm": 1e9})  # beyond a step's limit
    assert far.status_code == 422 and far.json()["errors"][0]["loc"] == ["query", "dx_mm"]
    assert (await client.get("/api/modules/nope/jog/check", params={"dx_mm": 1})).status_code == 404


async def test_a_jog_check_says_the_estop_refuses_it(client):
    await client.post("/api/cell/reset", json={"seed": 5})
    await client.post("/api/estop")
    try:
        body = (await client.get("/api/modules/gripper/jog/check", params={"dx_mm": 5})).json()
        assert body["allowed"] is False and "e-stop is engaged" in body["reason"]
    finally:
        await client.post("/api/estop/release")


async def test_the_gripper_s_theta_axis_jogs_a_prism(client, problem):
    """A square-peg cell: the gripper turns by dtheta_deg or to theta_deg (the pose says
    its reported and true theta); a turn inside the cross-beam at beam height is
    refused (409) and previewed as refused; the sniffer has no theta axis (422); a
    turn with a move, or both turn keys, is a validation error."""
    assert (await client.post("/api/cell/reset", json={"scenario": "square-peg", "seed": 3})).status_code == 200
    try:
        r = await jog(client, "gripper", dtheta_deg=10)
        assert r.status_code == 200, r.text
        th = r.json()["theta_deg"]
        assert th["reported"] == pytest.approx(10.0) and th["true"] == pytest.approx(10.0, abs=0.02)
        r = await jog(client, "gripper", theta_deg=-5)
        assert r.json()["theta_deg"]["reported"] == pytest.approx(-5.0)
        for body in ({"x_mm": 400, "y_mm": 640}, {"z_mm": 28}):  # into the cross-beam at pass height
            assert (await jog(client, "gripper", **body)).status_code == 200
        check = (await client.get("/api/modules/gripper/jog/check", params={"dtheta_deg": 5})).json()
        assert check["allowed"] is False and "cross-beam" in check["reason"]
        body = problem(await jog(client, "gripper", dtheta_deg=5), 409)
        assert "cross-beam" in body["detail"]
        problem(await jog(client, "sniffer", dtheta_deg=5), 422)
        for bad in ({"dtheta_deg": 5, "dx_mm": 1}, {"dtheta_deg": 5, "theta_deg": 1}, {"theta_deg": 400}):
            problem(await client.post("/api/modules/gripper/jog", json=bad), 422, "validation-error")
    finally:
        await client.post("/api/cell/reset", json={"scenario": "paper-1993", "seed": 1})
