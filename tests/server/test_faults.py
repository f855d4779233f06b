"""An unexpected fault is logged and answered as a problem, without a
traceback, and the cell is rolled back to its state before the command."""

from __future__ import annotations

import pytest

from twin.cell import Cell

pytestmark = pytest.mark.anyio


async def test_a_fault_in_a_command_rolls_the_cell_back(client, problem, monkeypatch, caplog):
    await client.post("/api/modules/gripper/jog", json={"dx_mm": 5})
    before = (await client.get("/api/cell")).json()
    real = Cell.jog

    def broken(self, *a, **kw):
        real(self, "gripper", delta_mm=[50.0, 0.0, 0.0])  # moves, then fails
        self.state.pegs_left[:] = -99
        raise RuntimeError("a bug")
    monkeypatch.setattr(Cell, "jog", broken)
    body = problem(await client.post("/api/modules/gripper/jog", json={"dx_mm": 1}), 500, "internal-fault")
    assert "rolled back" in body["detail"] and "a bug" not in body["detail"]
    assert "a bug" in caplog.text  # logged, with its traceback, in the log only
    after = (await client.get("/api/cell")).json()
    for key in ("modules", "parts", "t_s", "estimates"):
        assert after[key] == before[key], key
    monkeypatch.setattr(Cell, "jog", real)
    r = await client.post("/api/modules/gripper/jog", json={"dx_mm": 1})
    assert r.status_code == 200 and r.json()["reported_mm"]["x"] == 406.0
    hist = (await client.get("/api/events/history", params={"limit": 10000})).json()["events"]
    assert any(e["type"] == "error" and e["problem"]["status"] == 500 for e in hist)
    assert [e["command"] for e in hist if e["type"] == "rollback"] == ["jog"]


async def test_a_fault_outside_the_cell_is_a_problem(client, problem, monkeypatch):
    from server.hosting.scenarios import ScenarioRegistry

    def broken(self):
        raise RuntimeError("disk on fire")
    monkeypatch.setattr(ScenarioRegistry, "names", broken)
    body = problem(await client.get("/api/scenarios"), 500, "internal-fault")
    assert "incident" in body and "disk on fire" not in body["detail"]


async def test_a_failing_viewer_does_not_break_commands(client):
    def bad(event):
        raise RuntimeError("viewer fault")
    client.app.state.bus.subscribe(bad)
    assert (await client.post("/api/modules/gripper/jog", json={"dx_mm": 1})).status_code == 200
