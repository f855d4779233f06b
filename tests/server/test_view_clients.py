"""Each viewer's display toggles are its own (server/view/gui.py's Display): two
real websocket clients of one real viser server, each registered as the
browser's client is (its first camera message); what one ticks is shown or
hidden for it alone, the other is sent nothing of it, and a rebuild of the
scene (a reset) keeps each viewer's choice."""

from __future__ import annotations

import pytest
from viser._messages import GuiUpdateMessage, ViewerCameraMessage

from server.view.live import CellView
from tests.server.viser_client import connect, messages, send
from twin.cell import Cell
from twin.scenario import Scenario

CAMERA = ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.3, -0.3, 0.8), fov=1.0, near=0.001, far=100.0,
                             image_height=600, image_width=800, look_at=(0.3, 0.2, 0.0), up_direction=(0.0, 0.0, 1.0))


@pytest.fixture
def view():
    v = CellView(Cell(Scenario(), seed=3), port=0, animate=False)
    yield v
    v.close()


def checkbox(got: list[dict], label: str) -> dict | None:
    return next((m for m in got if m.get("type") == "GuiCheckboxMessage" and m["props"]["label"] == label), None)


def hides(got: list[dict], name: str) -> list[dict]:
    """The messages in `got` that hide the node `name` (any scope) or untick a checkbox."""
    return [m for m in got if (m.get("type") == "SetSceneNodeVisibilityMessage" and m["name"] == name
                               and not m["visible"]) or (m.get("type") == "GuiUpdateMessage"
                                                         and m["updates"].get("value") is False)]


def shows(got: list[dict], name: str) -> bool:
    return any(m.get("type") == "SetSceneNodeVisibilityMessage" and m["name"] == name and m["visible"] for m in got)


def viewer(view: CellView):
    """A connected, registered viewer and the uuid of its "Tool paths" and "Controller belief" boxes."""
    ws = connect(view.port)
    send(ws, CAMERA)
    got = messages(ws, until=lambda got: checkbox(got, "Tool paths") and checkbox(got, "Controller belief"))
    return ws, {label: checkbox(got, label)["uuid"] for label in ("Tool paths", "Controller belief")}


def test_a_toggle_in_one_viewer_does_not_change_another(view):
    a, boxes = viewer(view)
    b, _ = viewer(view)
    with a, b:  # (both registered: each was sent its boxes)
        send(a, GuiUpdateMessage(boxes["Tool paths"], {"value": False}))
        to_a = messages(a, until=lambda got: hides(got, "/cell/trail"), timeout=2.0)
        assert hides(to_a, "/cell/trail")  # a's own paths are hidden for a
        to_b = messages(b, timeout=1.0)
        assert not hides(to_b, "/cell/trail"), to_b  # b is told nothing of it: its box stays ticked, its paths shown
        shown = {cid: d.shown() for cid, d in view.displays.items()}
        assert sorted(s["trail"] for s in shown.values()) == [False, True], shown
        assert view.nodes.trail.visible  # the shared group is as it was


def test_each_viewers_choice_survives_a_reset(view):
    a, boxes = viewer(view)
    b, _ = viewer(view)
    with a, b:
        send(a, GuiUpdateMessage(boxes["Controller belief"], {"value": True}))
        assert shows(messages(a, until=lambda got: shows(got, "/cell/belief")), "/cell/belief")
        view.set_cell(Cell(Scenario(), seed=11))  # what the server does after a reset
        assert sorted(d.shown()["belief"] for d in view.displays.values()) == [False, True]
        assert not view.nodes.belief.visible
        # the rebuild sends no message of a's scope: its frame at /cell/belief (shown) still shadows the shared one
        to_a = messages(a, timeout=1.0)
        owner = {m.get("owner") for m in to_a if m.get("name") == "/cell/belief"}
        assert owner <= {""}, owner
