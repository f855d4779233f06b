"""The e-stop's priority path (the safety issue's e-stop items): the stop line on
a port and threads of its own engages while the API's event loop is held; the
main API's e-stop passes the Host check; a sweep whose grid overflows int64 is
a 422 at once while the e-stop answers."""

from __future__ import annotations

import asyncio
import select
import socket
import threading
import time

import httpx
import pytest

from server.hosting.stopline import StopLine
from tests.server import live_server

pytestmark = pytest.mark.anyio

#: eight axes whose product (5.26e22) wraps in int64 to 9,488, under the 10,000-point limit
OVERFLOWING = ["hole.clearance_um=10:40:811", "hole.spread_x_mm=1:2:778", "hole.spread_y_mm=1:2:892",
               "crossbeam.edge_noise_um=1:2:537", "crossbeam.latency_min_us=1:2:469",
               "crossbeam.latency_max_us=2:3:574", "modules.repeatability_um=1:2:749",
               "sniffer.edge_noise_um=1:2:863"]


async def test_the_stop_line_engages_while_the_event_loop_is_held(app_with):
    """The API's loop is blocked for 1.5 s (as a heavy request would block it): a
    POST to the stop line still engages and answers within a small fraction of that."""
    async with app_with() as c:
        app = c.app
        line = StopLine(app.state.stop, "127.0.0.1", 0).start()
        try:
            url = f"http://127.0.0.1:{line.port}/api/estop"
            took: list[float] = []

            def stop_from_outside():
                time.sleep(0.3)  # the loop is held by then
                t0 = time.monotonic()
                r = httpx.post(url, timeout=5.0)
                took.append(time.monotonic() - t0)
                assert r.status_code == 200 and r.json()["engaged"] is True, r.text

            t = threading.Thread(target=stop_from_outside)
            t.start()
            time.sleep(1.5)  # (deliberately blocking: the event loop runs nothing meanwhile)
            t.join(5)
            assert took and took[0] < 0.5, took
            assert app.state.host.estop_engaged
            assert (await c.get("/api/estop")).json()["engaged"] is True
            hist = (await c.get("/api/events/history")).json()["events"]
            cmd = [e for e in hist if e["type"] == "command" and e["command"] == "estop"]
            assert cmd and cmd[-1]["caller"]["via"] == "stop-line"
            assert [e for e in hist if e["type"] == "estop"][-1]["engaged"] is True
            # what else is asked of the stop line is refused as a problem, and releasing is not there
            r = httpx.post(f"http://127.0.0.1:{line.port}/api/estop/release")
            assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"
            r = httpx.delete(url)
            assert r.status_code == 405 and r.headers["allow"] == "GET, HEAD, POST"
            assert httpx.get(url).json() == {"engaged": True, "cancelled_jobs": []}
        finally:
            line.close()


async def test_an_estop_with_a_foreign_host_or_origin_engages(client, problem):
    problem(await client.get("/api/health", headers={"Host": "evil.example"}), 403, "host-not-allowed")
    r = await client.post("/api/estop", headers={"Host": "evil.example", "Origin": "http://evil.example"})
    assert r.status_code == 200 and r.json()["engaged"] is True
    assert (await client.get("/api/estop")).json()["engaged"] is True
    # releasing is not the safe direction: the door still applies
    problem(await client.post("/api/estop/release", headers={"Host": "evil.example"}), 403, "host-not-allowed")


async def test_an_overflowing_sweep_is_a_422_at_once_and_the_estop_answers_meanwhile(client, problem):
    async def sweep():
        t0 = time.monotonic()
        r = await client.post("/api/sweeps", json={"scenario": "paper-1993", "vary": OVERFLOWING})
        return r, time.monotonic() - t0

    async def estops():
        out = []
        for _ in range(5):
            t0 = time.monotonic()
            r = await client.post("/api/estop")
            out.append((r.status_code, time.monotonic() - t0))
        return out

    problem((await sweep())[0], 422)  # the first request after a start is cold (~50 ms of lazy imports)
    (r, took), stops = await asyncio.gather(sweep(), estops())
    body = problem(r, 422)
    assert "52" in body["detail"] and "this grid has 5" in body["detail"], body["detail"]  # the true count
    assert took < 0.1, took
    assert all(code == 200 and s < 0.1 for code, s in stops), stops


def test_workcell_serve_prints_and_opens_the_stop_line(tmp_path):
    proc, base, lines = live_server.start(tmp_path)
    try:
        health = httpx.get(f"{base}/api/health").json()
        port = health["estop_port"]
        assert port and any(f":{port}/api/estop" in line for line in lines), lines
        r = httpx.post(f"http://127.0.0.1:{port}/api/estop", content=b"anything", timeout=5.0)
        assert r.status_code == 200 and r.json()["engaged"] is True
        assert httpx.get(f"{base}/api/estop").json()["engaged"] is True
        # a request that never finishes its headers holds nothing: the line answers the next one
        with socket.create_connection(("127.0.0.1", port)) as idle:
            idle.sendall(b"POST /api/estop HTTP/1.1\r\nHost: x\r\n")
            assert httpx.post(f"http://127.0.0.1:{port}/api/estop", timeout=5.0).status_code == 200
    finally:
        assert live_server.stop(proc) == 0



async def test_a_request_trickling_into_the_stop_line_is_cut_at_its_deadline(app_with):
    """One byte every 0.3 s passes every read's 2 s timeout; the watchdog cuts the
    request at its 2 s deadline all the same, and the line serves the next one."""
    async with app_with() as c:
        line = StopLine(c.app.state.stop, "127.0.0.1", 0).start()
        try:
            with socket.create_connection(("127.0.0.1", line.port)) as s:
                t0, cut = time.monotonic(), None
                for b in b"POST /api/estop HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"y" * 40:
                    try:
                        s.sendall(bytes([b]))
                    except OSError:
                        cut = time.monotonic() - t0
                        break
                    if select.select([s], [], [], 0.3)[0] and s.recv(4096) == b"":
                        cut = time.monotonic() - t0
                        break
            assert cut is not None and 1.9 < cut < 3.5, cut
            assert httpx.post(f"http://127.0.0.1:{line.port}/api/estop", timeout=5.0).status_code == 200
        finally:
            line.close()
