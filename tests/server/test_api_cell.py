"""Health, the whole-cell state, reset, and the scenarios."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.anyio


async def test_health(client):
    r = await client.get("/api/health")
    assert r.status_code == 200
    h = r.json()
    assert h["status"] == "ok" and h["scenario"] == "paper-1993" and h["seed"] == 7
    assert h["time_scale"] == "instant" and h["estop_engaged"] is False and h["busy"] is None
    assert h["viewer_url"] is None and h["token_required"] is False


async def test_cell_state_has_everything(client):
    r = await client.get("/api/cell")
    assert r.status_code == 200
    s = r.json()
    assert set(s["modules"]) == {"gripper", "sniffer"}
    g = s["modules"]["gripper"]
    assert set(g["reported_mm"]) == {"x", "y", "z"} and set(g["true_mm"]) == {"x", "y", "z"}
    assert g["reported_mm"] != g["true_mm"]  # the hidden start offset
    assert set(s["beams"]) == {"M", "N", "P"} and "true_angle_deg" in s["beams"]["N"]
    assert s["calibration"] is None and s["estimates"] == {}
    assert s["parts"]["holding"] == "none" and s["parts"]["pegs_left"] > 0
    assert [h["hole"] for h in s["holes"]] == [0, 1, 2] and not any(h["filled"] for h in s["holes"])
    assert s["estop"] == {"engaged": False, "cancelled_jobs": []}
    assert s["scenario_name"] == "paper-1993" and s["viewer_url"] is None


async def test_reset_new_seed_and_scenario(client, problem):
    before = (await client.get("/api/cell")).json()
    await client.post("/api/modules/gripper/jog", json={"dx_mm": 50})
    r = await client.post("/api/cell/reset", json={"seed": 7})
    assert r.status_code == 200
    again = r.json()
    assert again["modules"]["gripper"]["true_mm"] == before["modules"]["gripper"]["true_mm"]
    assert again["t_s"] == 0.0
    other = (await client.post("/api/cell/reset", json={"seed": 8})).json()
    assert other["modules"]["gripper"]["true_mm"] != before["modules"]["gripper"]["true_mm"]
    fig3 = (await client.post("/api/cell/reset", json={"scenario": "paper-1993-fig3"})).json()
    assert fig3["scenario_name"] == "paper-1993-fig3" and fig3["seed"] == 8
    assert fig3["modules"]["sniffer"]["mount"] == "gripper"
    empty = await client.post("/api/cell/reset")  # no body: same scenario and seed
    assert empty.status_code == 200 and empty.json()["scenario_name"] == "paper-1993-fig3"


async def test_reset_errors(client, problem):
    body = problem(await client.post("/api/cell/reset", json={"scenario": "nope"}), 404, "not-found")
    assert "paper-1993" in body["valid"]
    problem(await client.post("/api/cell/reset", json={"scenario": "../etc/passwd"}), 404)
    problem(await client.post("/api/cell/reset", json={"seed": -1}), 422, "validation-error")
    problem(await client.post("/api/cell/reset", json={"seed": "7"}), 422)
    problem(await client.post("/api/cell/reset", json={"seed": 2**80}), 422)
    problem(await client.post("/api/cell/reset", json={"sed": 1}), 422)
    assert (await client.get("/api/cell")).json()["scenario_name"] == "paper-1993"


async def test_scenarios(client, problem):
    r = await client.get("/api/scenarios")
    assert r.status_code == 200
    lst = r.json()
    names = [s["name"] for s in lst["scenarios"]]
    assert "paper-1993" in names and lst["default"] == "paper-1993" and lst["current"] == "paper-1993"
    paper = next(s for s in lst["scenarios"] if s["name"] == "paper-1993")
    assert paper["valid"] and len(paper["rows"]) >= 1
    d = (await client.get("/api/scenarios/paper-1993")).json()
    assert d["parameters"]["hole"]["clearance_um"] == 25.0 and "[scenario]" in d["toml"]
    body = problem(await client.get("/api/scenarios/missing"), 404, "not-found")
    assert body["what"] == "scenario"


async def test_invalid_scenario_file(tmp_path, app_with, problem):
    (tmp_path / "good.toml").write_text('[scenario]\nname = "good"\n')
    (tmp_path / "bad.toml").write_text("[hole]\nclearance_um = -5\n")
    async with app_with(scenario_dir=tmp_path, scenario="good") as c:
        lst = (await c.get("/api/scenarios")).json()["scenarios"]
        bad = next(s for s in lst if s["name"] == "bad")
        assert not bad["valid"] and "clearance_um" in bad["error"]
        problem(await c.get("/api/scenarios/bad"), 422, "invalid-scenario")
        problem(await c.post("/api/cell/reset", json={"scenario": "bad"}), 422, "invalid-scenario")
        assert (await c.get("/api/cell")).json()["scenario_name"] == "good"  # unchanged


async def test_unknown_route_and_method_are_problems(client, problem):
    problem(await client.get("/api/nothing"), 404)
    problem(await client.delete("/api/health"), 405)


async def test_openapi_and_docs(client, problem):
    doc = (await client.get("/openapi.json")).json()
    paths = doc["paths"]
    for p in ["/api/health", "/api/cell", "/api/cell/reset", "/api/scenarios", "/api/scenarios/{name}",
              "/api/modules/{module}/jog", "/api/calibration/beams", "/api/calibration", "/api/localize/sniffer",
              "/api/localize/peg", "/api/localize/hole", "/api/insertions", "/api/campaigns", "/api/jobs/{job_id}",
              "/api/estop", "/api/estop/release", "/api/events"]:
        assert p in paths, p
    jog = paths["/api/modules/{module}/jog"]["post"]
    assert set(jog["responses"]) >= {"200", "404", "409", "422"}
    assert list(jog["responses"]["409"]["content"]) == ["application/problem+json"]
    assert doc["components"]["schemas"]["JogRequest"]["examples"]
    assert (await client.get("/docs")).status_code == 200


async def test_the_console_is_served_at_root(app_with, problem):
    from server.settings import STATIC_DIR
    assert (STATIC_DIR / "index.html").is_file()
    async with app_with(static_dir=STATIC_DIR) as c:
        r = await c.get("/")
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        assert (await c.get("/api/health")).status_code == 200
        assert (await c.get("/docs")).status_code == 200
        problem(await c.get("/api/nothing"), 404)


async def test_without_a_console_root_leads_to_the_docs(client):
    r = await client.get("/", follow_redirects=False)
    assert r.status_code in (302, 307) and r.headers["location"] == "/docs"
