"""The event stream: command events that a recorder can run again, results and
errors, and the SSE encoding with replay (`?since`, `Last-Event-ID`)."""

from __future__ import annotations

import json

import pytest

from server.hosting.bus import EventBus
from server.hosting.commands import COMMANDS
from server.hosting.host import CellHost
from server.hosting.scenarios import ScenarioRegistry
from server.settings import SCENARIO_DIR
from twin.errors import TwinError

pytestmark = pytest.mark.anyio


def parse_sse(text: str) -> list[dict]:
    out = []
    for block in text.split("\n\n"):
        fields: dict[str, str] = {}
        for line in block.splitlines():
            if line.startswith(":") or ":" not in line:
                continue
            k, _, v = line.partition(":")
            fields[k] = v.lstrip(" ")
        if "data" in fields:
            out.append({"id": fields.get("id"), "data": json.loads(fields["data"])})
    return out


async def history(c) -> list[dict]:
    return (await c.get("/api/events/history", params={"limit": 100000})).json()["events"]


async def test_command_events_wrap_every_command(client, job_done):
    await client.post("/api/modules/gripper/jog", json={"dx_mm": 3, "speed_mm_s": 50})
    await client.post("/api/modules/gripper/jog", json={"x_mm": 10})  # refused by an interlock
    evs = await history(client)
    cmds = [e for e in evs if e["type"] == "command"]
    assert [c["params"] for c in cmds] == [
        {"module": "gripper", "delta_mm": [3.0, 0.0, 0.0], "target_mm": None, "speed_mm_s": 50.0},
        {"module": "gripper", "delta_mm": None, "target_mm": [10.0, None, None], "speed_mm_s": None}]
    first, second = cmds
    after_first = [e for e in evs if e["seq"] > first["seq"]]
    assert after_first[0]["type"] == "motion"
    result = next(e for e in evs if e["type"] == "command_result")
    assert result["command_id"] == first["command_id"] and result["result"]["reported_mm"]["x"] == 403.0
    error = next(e for e in evs if e["type"] == "error")
    assert error["command_id"] == second["command_id"] and error["problem"]["status"] == 409
    assert [e["seq"] for e in evs] == list(range(1, len(evs) + 1))
    assert all("t_s" in e for e in evs)


async def test_a_recorder_can_run_the_commands_again(client, job_done):
    await client.post("/api/calibration/beams", json={"points_per_beam": 3})
    await client.post("/api/modules/sniffer/jog", json={"dx_mm": -20, "dy_mm": 10})
    await client.post("/api/localize/hole", json={"hole": 0, "guess_mm": [371.0, 1051.0]})
    r = await client.post("/api/insertions", json={"hole": 1})
    await job_done(client, r.headers["location"])
    await client.post("/api/modules/gripper/put-back")  # refused: holds nothing
    await client.post("/api/cell/reset", json={"seed": 11})
    await client.post("/api/modules/gripper/jog", json={"z_mm": 40})
    await client.post("/api/localize/peg")  # refused: not calibrated since the reset
    final = (await client.get("/api/cell")).json()
    evs = await history(client)

    bus = EventBus()
    host = CellHost(bus, ScenarioRegistry(SCENARIO_DIR), None)
    host.reset_cell("paper-1993", 7)
    results = []
    for e in evs:
        if e["type"] != "command":
            continue
        assert e["command"] in COMMANDS
        try:
            results.append(host.execute(e["command"], e["params"], {"host": "replay", "authenticated": False}))
        except TwinError as err:
            results.append(type(err).__name__)
    replayed = host.snapshot()
    for key in ("modules", "beams", "parts", "holes", "estimates", "calibration", "t_s", "seed"):
        assert replayed[key] == final[key], key
    originals = [e["result"] for e in evs if e["type"] == "command_result"]
    assert [r for r in results if isinstance(r, dict)] == originals


async def test_sse_replay_without_follow(client):
    await client.post("/api/modules/gripper/jog", json={"dx_mm": 1})
    r = await client.get("/api/events", params={"since": 0, "follow": "false"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
    msgs = parse_sse(r.text)
    assert [int(m["id"]) for m in msgs] == list(range(1, len(msgs) + 1))
    assert all(m["data"]["seq"] == int(m["id"]) for m in msgs)
    assert msgs[0]["data"]["type"] == "reset"
    r = await client.get("/api/events", params={"follow": "false"}, headers={"Last-Event-ID": "2"})
    assert [m["data"]["seq"] for m in parse_sse(r.text)][0] == 3


async def test_sse_says_when_history_was_lost(app_with):
    async with app_with(history=5) as c:
        for _ in range(5):
            await c.post("/api/modules/gripper/jog", json={"dx_mm": 1})
        msgs = parse_sse((await c.get("/api/events", params={"since": 1, "follow": "false"})).text)
        assert msgs[0]["data"]["type"] == "history_gap" and msgs[0]["data"]["from_seq"] == 2
        assert len(msgs) == 6


async def test_bad_event_queries(client, problem):
    problem(await client.get("/api/events", params={"since": -1}), 422)
    problem(await client.get("/api/events", params={"since": "x"}), 422)
    problem(await client.get("/api/events/history", params={"limit": 0}), 422)
