"""The 3D viewer's door (server/view/door.py): a real viser server on loopback
and a real websocket client (the `websockets` package viser uses). A page of
another origin, or a request under a name the viewer does not answer to (DNS
rebinding), fails at the handshake (403) and receives nothing; the viewer's own
page, the console's (which embeds it) and clients without a browser connect."""

from __future__ import annotations

import httpx
import pytest
import viser
from websockets.exceptions import InvalidStatus

from server.settings import Settings
from server.view.door import DoorNotInstalled, ViewerDoor, guarded_server
from server.view.live import CellView
from tests.server.viser_client import connect as connect_to
from tests.server.viser_client import messages
from twin.cell import Cell
from twin.scenario import Scenario

API_PORT = 8123  # the console's port in these settings (nothing listens there: the viewer only compares)


@pytest.fixture(scope="module")
def view():
    """The live viewer as the app starts it: told the API's settings."""
    v = CellView(Cell(Scenario(), seed=3), port=0, animate=False,
                 door=ViewerDoor.from_settings(Settings(port=API_PORT, allow_origins=("tools.example:9000",))))
    yield v
    v.close()


def connect(view: CellView, origin: str | None = None, host: str = "127.0.0.1"):
    return connect_to(view.port, origin, host)


def scene_comes(ws) -> bool:
    def gripper(got):
        return any(m.get("name") == "/cell/gripper" for m in got)
    return gripper(messages(ws, until=gripper))


def refused(view: CellView, origin: str | None = None, host: str = "127.0.0.1") -> int:
    with pytest.raises(InvalidStatus) as err:
        connect(view, origin, host).close()
    return err.value.response.status_code


def test_a_foreign_origin_is_refused_at_the_handshake(view):
    assert refused(view, "http://evil.example") == 403
    assert refused(view, "null") == 403  # a sandboxed page, a file
    assert refused(view, "http://127.0.0.1:9999") == 403  # a loopback page, but neither the viewer's nor the console's


def test_a_rebinding_host_is_refused_at_the_handshake(view):
    assert refused(view, host="evil.example") == 403
    assert refused(view, origin=f"http://evil.example:{view.port}", host="evil.example") == 403


def test_the_console_its_own_pages_and_clients_without_a_browser_connect(view):
    for origin in (f"http://localhost:{API_PORT}",  # the console's frame (api.js swaps the loopback name)
                   f"http://127.0.0.1:{API_PORT}",
                   f"http://127.0.0.1:{view.port}",  # the viewer's own page
                   "http://tools.example:9000",  # an --allow-origin
                   None):
        with connect(view, origin, host="localhost" if origin and "localhost" in origin else "127.0.0.1") as ws:
            assert scene_comes(ws), origin


def test_the_page_itself_is_behind_the_door(view):
    with httpx.Client(base_url=f"http://127.0.0.1:{view.port}", timeout=5) as c:
        assert c.get("/").status_code == 200
        assert c.get("/", headers={"Host": "evil.example"}).status_code == 403
        assert c.get("/", headers={"Origin": "http://evil.example"}).status_code == 403


def test_a_viewer_without_the_apis_settings_admits_pages_of_its_own_names_only():
    door = ViewerDoor.for_viewer("127.0.0.1")
    assert door.refusal(["127.0.0.1:8080"], ["http://localhost:5173"]) is None
    assert door.refusal(["127.0.0.1:8080"], ["http://evil.example"]) is not None
    assert door.refusal(["evil.example:8080"], []) is not None
    assert door.refusal(["127.0.0.1:8080", "localhost:8080"], []) is not None  # two Hosts: which one?
    assert door.refusal(["127.0.0.1:8080"], ["http://localhost:1", "http://localhost:2"]) is not None


def test_the_door_names_the_apis_names(view):
    door = ViewerDoor.from_settings(Settings(host="0.0.0.0", token="t", viewer_host="10.0.0.5", port=8000,
                                             allow_hosts=("cell.lan",)))
    assert door.refusal(["cell.lan:8080"], ["http://cell.lan:8000"]) is None
    assert door.refusal(["10.0.0.5:8080"], ["http://10.0.0.5:8080"]) is None
    assert door.refusal(["0.0.0.0:8080"], []) is not None
    assert door.refusal(["cell.lan:8080"], ["http://cell.lan:8001"]) is not None


def test_a_viser_that_serves_otherwise_does_not_start(monkeypatch):
    """If viser stops serving through websockets.asyncio.server.serve (a new viser),
    the door would not be installed: the viewer refuses to start, it does not serve open."""
    stopped = []

    class Elsewhere:
        def __init__(self, **_):
            pass

        def stop(self):
            stopped.append(True)

    monkeypatch.setattr(viser, "ViserServer", Elsewhere)
    with pytest.raises(DoorNotInstalled):
        guarded_server("127.0.0.1", 0, ViewerDoor.for_viewer("127.0.0.1"))
    assert stopped
