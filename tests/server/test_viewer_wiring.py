"""The 3D viewer is wired in the lifespan when it imports: it gets every bus
event, the new cell after a reset, is closed at shutdown, and its URL is
reported. A missing or failing viewer leaves the API running without it."""

from __future__ import annotations

import sys
import types

import pytest

pytestmark = pytest.mark.anyio


class FakeView:
    made: list[FakeView] = []

    def __init__(self, cell, host, port, time_scale=None, door=None):
        self.cell, self.host, self.port, self.time_scale, self.door = cell, host, port, time_scale, door
        self.url = f"http://{host}:{port or 9999}"
        self.events, self.cells, self.closed = [], [], False
        FakeView.made.append(self)

    def handle(self, event):
        self.events.append(event)

    def set_cell(self, cell):
        self.cells.append(cell)

    def close(self):
        self.closed = True


@pytest.fixture
def fake_view(monkeypatch):
    mod = types.ModuleType("server.view")
    mod.CellView = FakeView
    monkeypatch.setitem(sys.modules, "server.view", mod)
    FakeView.made.clear()
    return FakeView


async def test_the_viewer_is_wired(app_with, fake_view):
    async with app_with(viewer=True, viewer_port=0) as c:
        view = fake_view.made[0]
        assert view.port == 0 and view.host == "127.0.0.1" and view.time_scale == "instant"
        assert (await c.get("/api/health")).json()["viewer_url"] == view.url
        assert (await c.get("/api/cell")).json()["viewer_url"] == view.url
        await c.post("/api/modules/gripper/jog", json={"dx_mm": 1})
        assert "motion" in [e["type"] for e in view.events]
        await c.post("/api/cell/reset", json={"seed": 3})
        assert len(view.cells) == 1 and view.cells[0].seed == 3
        assert not view.closed
    assert view.closed


async def test_the_viewers_stay_on_loopback_when_the_api_is_exposed(app_with, fake_view):
    """The 3D viewers have no token: with the API on 0.0.0.0 behind one, the viewer
    still binds to 127.0.0.1 (and so does a playback's), unless told otherwise."""
    async with app_with(viewer=True, viewer_port=0, host="0.0.0.0", token="t0ken") as c:
        assert fake_view.made[0].host == "127.0.0.1"
        assert c.app.state.playback.host == "127.0.0.1"
    fake_view.made.clear()
    async with app_with(viewer=True, viewer_port=0, host="0.0.0.0", token="t0ken", viewer_host="0.0.0.0"):
        assert fake_view.made[0].host == "0.0.0.0"


async def test_no_viewer_when_disabled(app_with, fake_view):
    async with app_with(viewer=False) as c:
        assert (await c.get("/api/health")).json()["viewer_url"] is None
    assert fake_view.made == []


async def test_a_viewer_that_fails_to_start(app_with, monkeypatch, caplog):
    class Broken(FakeView):
        def __init__(self, *a, **kw):
            raise OSError("port in use")
    mod = types.ModuleType("server.view")
    mod.CellView = Broken
    monkeypatch.setitem(sys.modules, "server.view", mod)
    async with app_with(viewer=True) as c:
        assert (await c.get("/api/health")).json()["viewer_url"] is None
    assert "port in use" in caplog.text


async def test_the_real_viewer(app_with):
    pytest.importorskip("server.view")
    async with app_with(viewer=True, viewer_port=0) as c:
        url = (await c.get("/api/health")).json()["viewer_url"]
        assert url and url.startswith("http://127.0.0.1:")
        assert (await c.post("/api/modules/gripper/jog", json={"dx_mm": 1})).status_code == 200
