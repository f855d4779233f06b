"""With a token, every POST and DELETE needs `Authorization: Bearer <token>`;
GETs stay open. Command events say who sent them."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.anyio
TOKEN = "s3cret-token"


async def test_token_required_for_changes(app_with, problem):
    async with app_with(token=TOKEN) as c:
        assert (await c.get("/api/health")).json()["token_required"] is True
        assert (await c.get("/api/cell")).status_code == 200
        r = await c.post("/api/modules/gripper/jog", json={"dx_mm": 1})
        body = problem(r, 401, "unauthorized")
        assert r.headers["www-authenticate"].startswith("Bearer")
        assert "Bearer" in body["detail"]
        for headers in ({"Authorization": "Bearer wrong"}, {"Authorization": f"Basic {TOKEN}"},
                        {"Authorization": TOKEN}):
            problem(await c.post("/api/estop/release", headers=headers), 401, "unauthorized")
        problem(await c.delete("/api/jobs/whatever"), 401, "unauthorized")
        problem(await c.post("/api/cell/reset"), 401)
        good = {"Authorization": f"Bearer {TOKEN}"}
        assert (await c.post("/api/modules/gripper/jog", json={"dx_mm": 1}, headers=good)).status_code == 200
        problem(await c.delete("/api/jobs/whatever", headers=good), 404)
        hist = (await c.get("/api/events/history")).json()["events"]
        cmd = [e for e in hist if e["type"] == "command"]
        assert len(cmd) == 1 and cmd[0]["caller"]["authenticated"] is True
        assert cmd[0]["caller"]["host"] == "127.0.0.1"


async def test_without_token_callers_are_anonymous(client):
    assert (await client.post("/api/modules/gripper/jog", json={"dx_mm": 1},
                              headers={"Authorization": "Bearer anything"})).status_code == 200
    hist = (await client.get("/api/events/history")).json()["events"]
    assert [e["caller"]["authenticated"] for e in hist if e["type"] == "command"] == [False]
