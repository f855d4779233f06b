"""Recording a session through the API (httpx against the app), and /api/sessions."""

from __future__ import annotations

import io
import json
import time

from mcap.reader import make_reader

from server.sessions.format import read

from .conftest import assert_problem


def wait_job(client, location: str, timeout_s: float = 30.0) -> dict:
    for _ in range(int(timeout_s / 0.02)):
        job = client.get(location).json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.02)
    raise AssertionError(f"job did not end: {job}")


def test_a_session_through_the_api_is_recorded(app_with, tmp_path):
    with app_with() as c:
        assert (c.post("/api/cell/reset", json={"seed": 3})).status_code == 200
        r = c.post("/api/calibration/beams", json={"module": "gripper", "points_per_beam": 3})
        assert r.status_code == 200, r.text
        r = c.post("/api/insertions", json={"hole": 1})
        assert r.status_code == 202
        job = wait_job(c, r.headers["Location"])
        assert job["status"] == "succeeded"
        listing = (c.get("/api/sessions")).json()
        live = listing["recording"]
        assert listing["folder"] == str(tmp_path / "data" / "recordings")
        ids = [s["id"] for s in listing["sessions"]]
        assert len(ids) == 2 and ids[0] == live  # newest first: the reset to seed 3, then the server's start
        now, first = listing["sessions"]
        assert first["seed"] == 7 and not first["cut"] and first["ended"] and not first["live"]
        assert now["seed"] == 3 and now["live"] and not now["cut"] and now["scenario"] == "paper-1993"
        assert now["commands"] == 3 and now["insertions"] == 1 and now["duration_s"] > 10
        one = (c.get(f"/api/sessions/{live}")).json()
        assert one["header"]["seed"] == 3 and one["header"]["scenario"]["data"]["hole"]["clearance_um"] == 25.0
        r = c.get(f"/api/sessions/{live}/events")
        assert r.status_code == 200 and r.headers["content-type"].startswith("application/x-ndjson")
        lines = [json.loads(x) for x in r.text.splitlines()]
        assert lines[0]["format"] == "workcell-twin-recording" and len(lines) == one["event_count"] + 1
        kinds = [e["type"] for e in lines[1:]]
        assert kinds[:2] == ["command", "reset"] and "insertion_result" in kinds and "job" in kinds
        cmds = [e for e in lines[1:] if e["type"] == "command"]
        assert [e["command"] for e in cmds] == ["reset", "calibrate", "insert"]
        assert cmds[2]["params"] == {"hole": 1} and cmds[2]["job_id"] == job["job_id"]
        assert cmds[1]["caller"]["host"] and cmds[1]["caller"]["authenticated"] is False
    # at shutdown the recording is ended cleanly
    rec = read(tmp_path / "data" / "recordings" / f"{live}.jsonl")
    assert not rec.cut and rec.end["reason"] == "shutdown"


def test_delete_and_problems(app_with):
    with app_with() as c:
        first = (c.get("/api/sessions")).json()["recording"]
        assert_problem(c.delete(f"/api/sessions/{first}"), 409, "session-in-use")
        c.post("/api/cell/reset", json={"seed": 1})
        body = assert_problem(c.get("/api/sessions/no-such-session"), 404, "not-found")
        assert body["what"] == "session" and first in body["valid"]
        assert_problem(c.get("/api/sessions/no-such/events"), 404, "not-found")
        assert_problem(c.get("/api/sessions/..%2F..%2Fetc"), 404)
        assert (c.delete(f"/api/sessions/{first}")).status_code == 204
        assert_problem(c.get(f"/api/sessions/{first}"), 404, "not-found")
        assert first not in [s["id"] for s in (c.get("/api/sessions")).json()["sessions"]]
        assert_problem(c.get(f"/api/sessions/{first}/export", params={"format": "zip"}), 422)


def test_delete_needs_the_token(app_with):
    with app_with(token="s3cret") as c:
        old = (c.get("/api/sessions")).json()["recording"]
        auth = {"Authorization": "Bearer s3cret"}
        c.post("/api/cell/reset", json={"seed": 1}, headers=auth)
        assert_problem(c.delete(f"/api/sessions/{old}"), 401, "unauthorized")
        assert (c.delete(f"/api/sessions/{old}", headers=auth)).status_code == 204


def test_export_routes(app_with, golden, tmp_path):
    data = tmp_path / "data"
    golden("estop", data / "recordings")
    with app_with(data_dir=data) as c:
        r = c.get("/api/sessions/estop/export", params={"format": "mcap"})
        assert r.status_code == 200 and 'filename="estop.mcap"' in r.headers["content-disposition"]
        reader = make_reader(io.BytesIO(r.content))
        assert {ch.topic for ch in reader.get_summary().channels.values()} == {"/scene", "/tf", "/workcell/events"}
        r = c.get("/api/sessions/estop/export", params={"format": "html", "fps": 2})
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        assert "window.__VISER_EMBED_DATA__" in r.text


def test_the_session_listing_is_paged_newest_first(app_with):
    with app_with() as c:
        for seed in (1, 2, 3):
            assert c.post("/api/cell/reset", json={"seed": seed}).status_code == 200
        listing = c.get("/api/sessions").json()
        everything = [s["id"] for s in listing["sessions"]]
        assert len(everything) == 4 and everything[0] == listing["recording"] and listing["next_cursor"] is None
        assert everything == sorted(everything, reverse=True)
        ids, cursor = [], None
        while True:
            page = c.get("/api/sessions", params={"limit": 3, **({"cursor": cursor} if cursor else {})}).json()
            ids += [s["id"] for s in page["sessions"]]
            cursor = page["next_cursor"]
            if cursor is None:
                break
        assert ids == everything
        assert_problem(c.get("/api/sessions", params={"cursor": "../x"}), 422)
        assert_problem(c.get("/api/sessions", params={"limit": 0}), 422)
