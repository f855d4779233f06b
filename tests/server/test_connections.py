"""The API's connections are bounded (server.transport), through a real server
on loopback: a request whose headers never end and a body that stops are
closed; connections and event streams beyond their limits get a 503 problem
with Retry-After, while the stop line still engages; accept() failures are
logged at a bounded rate."""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import time

import httpx

from server.transport import AcceptErrorLog
from tests.server import live_server


def closed_within(sock: socket.socket, seconds: float) -> float | None:
    """Seconds until the server closed `sock` (None: still open after `seconds`)."""
    sock.settimeout(seconds)
    t0 = time.monotonic()
    try:
        while sock.recv(4096):
            pass
    except TimeoutError:
        return None
    except ConnectionResetError:
        pass
    return time.monotonic() - t0


def test_half_sent_headers_and_stalled_bodies_are_closed(tmp_path):
    proc, base, _ = live_server.start(tmp_path, "--header-timeout", "0.5", "--idle-timeout", "0.5")
    port = int(base.rsplit(":", 1)[1])
    try:
        with socket.create_connection(("127.0.0.1", port)) as s:
            s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # and never the blank line
            took = closed_within(s, 5.0)
            assert took is not None and took < 2.0, took
        with socket.create_connection(("127.0.0.1", port)) as s:  # nothing sent at all
            assert closed_within(s, 5.0) is not None
        with socket.create_connection(("127.0.0.1", port)) as s:
            s.sendall(b"POST /api/modules/gripper/jog HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                      b"Content-Type: application/json\r\nContent-Length: 100\r\n\r\n{\"dx_mm\"")
            took = closed_within(s, 5.0)
            assert took is not None and took < 2.0, took
        assert httpx.get(f"{base}/api/health").status_code == 200  # and the server serves on
    finally:
        assert live_server.stop(proc) == 0


def test_connections_beyond_the_limit_get_a_503_and_the_stop_line_engages(tmp_path):
    proc, base, _ = live_server.start(tmp_path, "--max-connections", "20", "--header-timeout", "30")
    port = int(base.rsplit(":", 1)[1])
    idle: list[socket.socket] = []
    try:
        stop_port = httpx.get(f"{base}/api/health").json()["estop_port"]
        for _ in range(20):
            s = socket.create_connection(("127.0.0.1", port))
            s.sendall(b"GET /api/health HTTP/1.1\r\n")
            idle.append(s)
        time.sleep(0.2)
        r = httpx.get(f"{base}/api/health", timeout=5.0)
        assert r.status_code == 503 and r.headers["retry-after"] == "2"
        assert r.headers["content-type"] == "application/problem+json"
        assert json.loads(r.text)["type"] == "/problems/overloaded"
        r = httpx.post(f"http://127.0.0.1:{stop_port}/api/estop", timeout=5.0)
        assert r.status_code == 200 and r.json()["engaged"] is True
        for s in idle:
            s.close()
        idle.clear()
        time.sleep(0.2)
        assert httpx.get(f"{base}/api/estop", timeout=5.0).json()["engaged"] is True
    finally:
        for s in idle:
            s.close()
        assert live_server.stop(proc) == 0


def test_event_streams_beyond_the_limit_get_a_503(tmp_path):
    proc, base, _ = live_server.start(tmp_path, "--max-event-streams", "2")
    try:
        with httpx.Client(base_url=base, timeout=10.0) as a, httpx.Client(base_url=base, timeout=10.0) as b:
            with a.stream("GET", "/api/events") as s1, b.stream("GET", "/api/events") as s2:
                assert s1.status_code == s2.status_code == 200
                lines = s1.iter_lines(), s2.iter_lines()  # (held: a dropped iterator closes its stream)
                assert [next(it) for it in lines] == ["retry: 2000"] * 2  # both stream: the server counts them
                r = httpx.get(f"{base}/api/events", timeout=5.0)
                assert r.status_code == 503 and int(r.headers["retry-after"]) > 0
                assert r.json()["type"] == "/problems/overloaded"
                # a replay that ends is not a stream held open: it is served
                assert httpx.get(f"{base}/api/events", params={"follow": "false"}).status_code == 200
    finally:
        assert live_server.stop(proc) == 0


def test_accept_errors_are_logged_at_a_bounded_rate(caplog):
    now = [0.0]
    handler = AcceptErrorLog(every_s=10.0, clock=lambda: now[0])
    loop = asyncio.new_event_loop()
    try:
        ctx = {"message": "socket.accept() out of system resource", "exception": OSError(24, "Too many open files")}
        with caplog.at_level(logging.ERROR, logger="workcell.server"):
            for i in range(20_000):
                now[0] = i * 0.001  # 20,000 failures in 20 s
                handler(loop, ctx)
        lines = [r.getMessage() for r in caplog.records if "socket.accept()" in r.getMessage()]
        assert len(lines) == 2, lines
        assert "9999 more like it" in lines[1], lines
    finally:
        loop.close()


def test_health_reports_the_event_loops_lag(tmp_path):
    proc, base, _ = live_server.start(tmp_path)
    try:
        time.sleep(0.3)
        lag = httpx.get(f"{base}/api/health").json()["loop_lag"]
        assert lag["interval_ms"] == 50 and len(lag["per_minute"]) >= 1
        assert 0 <= lag["worst_this_minute_ms"] <= lag["worst_ms"] < 10_000
    finally:
        assert live_server.stop(proc) == 0
