"""Calibration and the three localizations: each estimate beside its truth."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.anyio


async def test_calibrate_then_read_it(client):
    assert (await client.get("/api/calibration")).json() == {"calibrated": False, "calibration": None}
    r = await client.post("/api/calibration/beams", json={"module": "gripper", "points_per_beam": 3})
    assert r.status_code == 200
    rep = r.json()
    assert rep["module"] == "gripper" and set(rep["beams"]) == {"M", "N", "P"}
    m = rep["beams"]["M"]
    for key in ("angle_deg", "true_angle_deg", "nominal_angle_deg", "angle_error_mrad", "offset_error_um",
                "residual_rms_um"):
        assert isinstance(m[key], float), key
    assert abs(m["angle_error_mrad"]) < 5 and abs(m["offset_error_um"]) < 50
    got = (await client.get("/api/calibration")).json()
    assert got["calibrated"] and got["calibration"] == rep
    assert (await client.get("/api/cell")).json()["calibration"] == rep


async def test_calibrate_with_the_sniffer_and_no_body(client):
    assert (await client.post("/api/calibration/beams", json={"module": "sniffer"})).json()["module"] == "sniffer"
    assert (await client.post("/api/calibration/beams")).json()["module"] == "gripper"


@pytest.mark.parametrize("body, status", [({"module": "arm"}, 404), ({"points_per_beam": 1}, 422),
                                          ({"points_per_beam": 51}, 422), ({"points_per_beam": 2.5}, 422),
                                          ({"modul": "gripper"}, 422)])
async def test_calibration_errors(client, problem, body, status):
    problem(await client.post("/api/calibration/beams", json=body), status)


async def test_localizations_need_a_calibration(client, problem):
    for path in ("/api/localize/sniffer", "/api/localize/peg"):
        body = problem(await client.post(path), 409, "interlock")
        assert "not calibrated" in body["detail"]


async def test_localize_sniffer_peg_and_hole(client):
    assert (await client.post("/api/calibration/beams")).status_code == 200
    s = (await client.post("/api/localize/sniffer")).json()
    assert s["what"] == "sniffer" and set(s["estimate"]) == {"x_mm", "y_mm"} and set(s["truth"]) == {"x_mm", "y_mm"}
    assert 0 <= s["error_um"]["radial"] < 30 and "error_um" in s["diameter"]
    p = (await client.post("/api/localize/peg")).json()
    assert p["what"] == "peg" and p["error_um"]["radial"] < 30
    assert (await client.get("/api/cell")).json()["parts"]["holding"] == "peg"
    h = (await client.post("/api/localize/hole", json={"hole": 2})).json()
    assert h["what"] == "hole" and h["hole"] == 2 and len(h["edges_mm"]) == 4
    assert h["error_um"]["radial"] < 50
    est = (await client.get("/api/cell")).json()["estimates"]
    assert {"sniffer", "peg", "hole:2", "calibration"} <= set(est)


async def test_hole_errors(client, problem):
    assert (await client.post("/api/calibration/beams")).status_code == 200
    body = problem(await client.post("/api/localize/hole", json={"hole": 7}), 404, "not-found")
    assert body["valid"] == ["0", "1", "2"]
    for bad in ({"hole": -1}, {"hole": "1"}, {"hole": 1.5}, {}, {"hole": 1, "guess_mm": [1]},
                {"hole": 1, "guess_mm": [1, 2, 3]}, {"hole": 1, "guess_mm": [1e9, 0]}, {"hole": 1, "x": 0}):
        problem(await client.post("/api/localize/hole", json=bad), 422)
    # a guess far from every hole: the spiral finds nothing (a strategy failure, not a server fault)
    body = problem(await client.post("/api/localize/hole", json={"hole": 1, "guess_mm": [200.0, 1100.0]}),
                   409, "strategy-failed")
    assert "spiral" in body["detail"]
    assert (await client.get("/api/cell")).status_code == 200
