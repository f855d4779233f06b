"""Record a session over HTTP, export it to MCAP with the command line, and read
the MCAP file back.

The server records every session of the cell into `--data-dir` (one JSON line
per event, under `recordings/`; each reset starts a new recording). The script
starts `workcell serve` as a subprocess with a temporary data folder, resets the
cell (a fresh recording), calibrates, jogs the sniffer and runs one insertion job,
all through the REST API, and stops the server with SIGINT so the recording ends
cleanly. It then runs

    workcell export SESSION_ID --format mcap -o session.mcap

(with `WORKCELL_DATA_DIR` pointing at that folder, so the session id resolves),
and opens the file with the `mcap` package: its metadata, each channel's topic,
schema and message count, and the kinds of event on /workcell/events. Foxglove
opens the same file (scene on /scene, module poses on /tf).

Run it from anywhere (it writes only to a temporary folder; a few seconds):

    .venv/bin/python examples/04_export_mcap.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import httpx
from _local_server import Server, check, workcell  # (this folder: the examples' local server)
from mcap.reader import make_reader


def record_session(url: str, seed: int) -> str:
    """Drive the cell through one insertion; the id of the session that recorded it."""
    with httpx.Client(base_url=url, timeout=120) as c:
        check(c.post("/api/cell/reset", json={"seed": seed}))  # a new cell: a new recording
        check(c.post("/api/calibration/beams"))
        pose = check(c.post("/api/modules/sniffer/jog", json={"dx_mm": 20.0, "dy_mm": 0.0, "dz_mm": 0.0}))
        r = c.post("/api/insertions", json={"hole": 0})
        check(r)
        while (job := check(c.get(r.headers["location"])))["status"] in ("queued", "running"):
            time.sleep(0.05)
        if job["status"] != "succeeded":
            sys.exit(f"the insertion job {job['status']}: {job['error']}")
        out = job["result"]["outcome"]
        sessions = check(c.get("/api/sessions"))
        live = check(c.get(f"/api/sessions/{sessions['recording']}"))
    rep, true = pose["reported_mm"], pose["true_mm"]
    print(f"recorded over HTTP: reset (seed {seed}); calibration; sniffer jogged +20 mm in x to "
          f"({rep['x']:.3f}, {rep['y']:.3f}) mm reported, ({true['x']:.3f}, {true['y']:.3f}) mm true; "
          "insertion into hole 0: " + ("inserted" if out["inserted"] else "NOT inserted")
          + f" ({out['radial_error_um']:.2f} um miss)")
    print(f"session {live['id']}: {live['event_count']} events, {live['duration_s']:.2f} s simulated "
          f"({len(sessions['sessions'])} sessions in {Path(sessions['folder']).name}/)")
    return live["id"]


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="workcell-example-") as tmp:
        tmp_path = Path(tmp)
        with Server(tmp_path, seed=0) as server:
            session = record_session(server.url, seed=7)
        print(f"server stopped with SIGINT: exit status {server.returncode}")

        out = tmp_path / "session.mcap"
        cmd = [*workcell(), "export", session, "--format", "mcap", "-o", str(out)]
        env = {**os.environ, "WORKCELL_DATA_DIR": str(tmp_path / "data")}
        done = subprocess.run(cmd, env=env, cwd=tmp, capture_output=True, text=True, timeout=60)
        if done.returncode != 0:
            sys.exit(f"workcell export failed ({done.returncode}):\n{done.stderr}")
        print(f"\n$ workcell export {session} --format mcap -o session.mcap\n{done.stdout.strip()}")

        with out.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            stats = summary.statistics
            print(f"\n{out.name}: {out.stat().st_size} bytes, {stats.message_count} messages, "
                  f"{(stats.message_end_time - stats.message_start_time) / 1e9:.2f} s of log time")
            for md in reader.iter_metadata():
                print(f"metadata {md.name}: " + ", ".join(f"{k}={v}" for k, v in md.metadata.items()))
            print(f"\n{'topic':20}{'schema':28}{'encoding':10}{'messages':>9}")
            for cid, ch in sorted(summary.channels.items()):
                schema = summary.schemas[ch.schema_id]
                print(f"{ch.topic:20}{schema.name:28}{ch.message_encoding:10}"
                      f"{stats.channel_message_counts.get(cid, 0):>9}")
            kinds = Counter(json.loads(m.data)["type"] for _, _, m in reader.iter_messages(topics=["/workcell/events"]))
        print("\n/workcell/events by type: " + ", ".join(f"{k} {n}" for k, n in kinds.most_common()))


if __name__ == "__main__":
    main()
