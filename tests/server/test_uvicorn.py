"""Against a real uvicorn on a free loopback port, in its own process: start,
drive an insertion over HTTP while reading the SSE stream, shut down cleanly
(with the stream still connected)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import httpx
import pytest

from tests.server.live_server import REPO, start, stop


def read_sse(url: str, out: list[dict], ended: threading.Event) -> None:
    try:
        with httpx.stream("GET", url, timeout=httpx.Timeout(30.0, read=60.0)) as r:
            data = []
            for line in r.iter_lines():
                if line.startswith("data:"):
                    data.append(line[5:].strip())
                elif line == "" and data:
                    out.append(json.loads("\n".join(data)))
                    data = []
    except httpx.HTTPError:
        pass
    finally:
        ended.set()


@pytest.mark.slow
def test_drive_an_insertion_over_http(tmp_path):
    proc, base, lines = start(tmp_path, "--time-scale", "50")
    try:
        events: list[dict] = []
        ended = threading.Event()
        reader = threading.Thread(target=read_sse, args=(f"{base}/api/events?since=0", events, ended), daemon=True)
        reader.start()
        with httpx.Client(base_url=base, timeout=30.0) as c:
            h = c.get("/api/health").json()
            assert h["status"] == "ok" and h["viewer_url"] is None
            assert c.post("/api/calibration/beams").status_code == 200
            r = c.post("/api/insertions", json={"hole": 1})
            assert r.status_code == 202 and r.headers["location"].startswith("/api/jobs/")
            job = r.json()
            while job["status"] in ("queued", "running"):
                time.sleep(0.05)
                job = c.get(r.headers["location"]).json()
            assert job["status"] == "succeeded", job
            assert job["result"]["outcome"]["inserted"] is True
            r = c.post("/api/modules/gripper/jog", json={"x_mm": 10})
            assert r.status_code == 409 and r.headers["content-type"].startswith("application/problem+json")
            last = c.get("/api/health").json()["last_event_seq"]
        t0 = time.monotonic()
        while len(events) < last and time.monotonic() - t0 < 5:
            time.sleep(0.02)
        assert [e["seq"] for e in events] == list(range(1, last + 1))  # nothing lost, in order
        types = {e["type"] for e in events}
        assert {"reset", "command", "motion", "switch", "estimate", "insertion_result", "command_result",
                "job", "error"} <= types
        assert not ended.is_set()  # the stream is still open...
    finally:
        rc = stop(proc)
    assert rc == 0, "".join(lines)
    assert ended.wait(2)  # ...and the shutdown ended it
    assert "Traceback" not in "".join(lines)


@pytest.mark.slow
def test_python_m_server_prints_addresses_and_refuses_exposure(tmp_path):
    proc, base, lines = start(tmp_path, "--time-scale", "instant")
    try:
        assert base.startswith("http://127.0.0.1:")
        deadline = time.monotonic() + 10  # (the line after the address: read by start()'s drain thread)
        while not any("3D viewer" in ln for ln in lines) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert any("3D viewer" in ln for ln in lines)
        assert httpx.get(f"{base}/openapi.json").json()["info"]["title"] == "Workcell Twin"
    finally:
        assert stop(proc) == 0
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("WORKCELL_TOKEN", None)
    r = subprocess.run([sys.executable, "-m", "server", "--host", "0.0.0.0", "--no-viewer"], env=env,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "not a loopback address" in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_a_server_stopped_or_killed_mid_campaign_leaves_no_process_behind(tmp_path, how):
    """A campaign job's chunks run in worker processes (from the server's fork
    server). Stopped (SIGTERM, an operator's Ctrl-C) or killed (SIGKILL: no
    handler runs) while they work, the server leaves none of them, nor the fork
    server, behind."""
    import signal

    from tests.processes import descendants, kill_left, outlived

    proc, base, _ = start(tmp_path, "--time-scale", "instant", "--campaign-processes", "2")
    kids: set[int] = set()
    try:
        r = httpx.post(f"{base}/api/campaigns", json={"scenario": "paper-1993", "trials": 300_000, "seed": 1})
        assert r.status_code == 202, r.text
        job = f"{base}{r.headers['location']}"
        deadline = time.monotonic() + 30
        while httpx.get(job).json()["progress"].get("done_trials", 0) < 8000:  # the workers at work
            assert time.monotonic() < deadline, "the campaign did not start"
            time.sleep(0.1)
        kids = descendants(proc.pid)
        assert len(kids) >= 3, kids  # the fork server and the two workers (and the resource tracker)
        if how == "SIGTERM":
            proc.send_signal(signal.SIGTERM)
        else:
            proc.kill()
        assert proc.wait(10) == (0 if how == "SIGTERM" else -signal.SIGKILL)
        assert not outlived(kids), "processes outlived the server"
    finally:
        if proc.poll() is None:
            proc.kill()
        kill_left(kids, b"multiprocessing")  # (had it failed: a leftover also holds the server's stdout open)
        proc.wait(10)
        proc.drain.join(5)
        proc.stdout.close()
