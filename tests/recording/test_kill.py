"""A real server process killed hard (SIGKILL) in the middle of a job: after a
restart, its recording reads back up to the cut, and the reader says it was cut."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from server.sessions.format import read
from server.sessions.verify import verify

from .conftest import REPO

pytestmark = pytest.mark.slow


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(port: int, data: Path, log: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("WORKCELL_TOKEN", None)
    out = open(log, "ab")
    try:
        proc = subprocess.Popen([sys.executable, "-m", "server", "--port", str(port), "--no-viewer", "--time-scale",
                                 "8", "--seed", "3", "--data-dir", str(data), "--log-level", "warning"],
                                cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT)
    finally:
        out.close()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1.0).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    proc.kill()
    raise AssertionError(f"the server did not start: {log.read_text()[-2000:]}")


def test_kill_9_mid_job_then_restart_reads_back_to_the_cut(tmp_path):
    data, log = tmp_path / "data", tmp_path / "server.log"
    port = free_port()
    proc = start(port, data, log)
    try:
        api = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0)
        live = api.get("/api/sessions").json()["recording"]
        assert api.post("/api/calibration/beams", json={"module": "gripper", "points_per_beam": 3}).status_code == 200
        r = api.post("/api/insertions", json={"hole": 1})
        assert r.status_code == 202, r.text
        location = r.headers["Location"]
        t0 = time.monotonic()
        while True:  # in the middle of the job: running, and moving
            job = api.get(location).json()
            if job["status"] == "running" and job["progress"].get("events", 0) > 30:
                break
            assert job["status"] in ("queued", "running") and time.monotonic() - t0 < 60, job
            time.sleep(0.01)
        api.close()
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(10) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

    path = data / "recordings" / f"{live}.jsonl"
    rec = read(path)
    assert rec.cut and rec.end is None  # the reader says it was cut
    whole = path.read_bytes().count(b"\n") - 1  # every whole line after the header is an event
    assert len(rec.events) == whole
    cmds = [e for e in rec.events if e["type"] == "command"]
    assert [c["command"] for c in cmds] == ["calibrate", "insert"]
    insert_id = cmds[-1]["command_id"]
    assert not any(e.get("command_id") == insert_id and e["type"] in ("command_result", "error") for e in rec.events)
    assert sum(1 for e in rec.events if e["type"] == "motion") > 10  # it was moving when it died
    assert verify(path).ok  # up to the cut, the recording is what the twin does

    proc = start(port, data, log)  # a restart on the same data folder
    try:
        api = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0)
        listing = api.get("/api/sessions").json()
        by_id = {s["id"]: s for s in listing["sessions"]}
        assert live in by_id and listing["recording"] != live and listing["recording"] in by_id
        old = by_id[live]
        assert old["cut"] and not old["live"] and not old["ended"] and old["event_count"] == len(rec.events)
        lines = api.get(f"/api/sessions/{live}/events").text.splitlines()
        last = json.loads(lines[-1])
        assert len(lines) == 1 + len(rec.events) and last.pop("chain") and last == rec.events[-1]
        api.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    restarted = read(data / "recordings" / f"{listing['recording']}.jsonl")
    assert not restarted.cut and restarted.end["reason"] == "shutdown"  # a clean stop ends its recording
