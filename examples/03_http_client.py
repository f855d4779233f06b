"""Drive an insertion over HTTP: start the real server, calibrate, run the
insertion job, poll it, print the outcome.

The script starts `workcell serve` as a subprocess on a free port (no 3D viewer,
`--time-scale instant` so motions do not wait, recordings into a temporary
folder), waits for `GET /api/health`, then uses only the REST API through httpx:

    POST /api/calibration/beams        the beam calibration (answers when done)
    POST /api/insertions {"hole": 1}   202 Accepted, Location: /api/jobs/{id}
    GET  /api/jobs/{id}                until the job is no longer queued or running

and shows that a second insertion into the filled hole is refused with 409 and
an RFC 9457 problem body. It then stops the server with SIGINT, as Ctrl-C would.

Run it from anywhere (it writes only to a temporary folder; a few seconds):

    .venv/bin/python examples/03_http_client.py
    .venv/bin/python examples/03_http_client.py --time-scale 10   # motions paced 10x real time
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import httpx
from _local_server import Server, check  # (this folder: the examples' local server)


def wait_for_job(c: httpx.Client, url: str) -> dict:
    """Poll a job until it ends; print each phase it reports on the way."""
    seen = None
    while True:
        job = check(c.get(url))
        phase = (job["status"], job["progress"].get("phase"))
        if phase != seen and job["status"] in ("queued", "running"):
            print(f"  job {job['job_id']}: {job['status']}" + (f", phase {phase[1]}" if phase[1] else ""))
            seen = phase
        if job["status"] not in ("queued", "running"):
            return job
        time.sleep(0.05)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=7, help="the served cell's seed (default 7)")
    p.add_argument("--hole", type=int, default=1, help="the hole to insert into (default 1)")
    p.add_argument("--time-scale", default="instant", help="simulated s per wall s, or 'instant' (default)")
    args = p.parse_args()

    with tempfile.TemporaryDirectory(prefix="workcell-example-") as tmp:
        with Server(Path(tmp), seed=args.seed, time_scale=args.time_scale) as server:
            with httpx.Client(base_url=server.url, timeout=120) as c:
                health = check(c.get("/api/health"))
                print(f"server {server.url}: workcell {health['version']}, scenario {health['scenario']}, "
                      f"seed {health['seed']}, time scale {health['time_scale']}")

                cal = check(c.post("/api/calibration/beams", json={"module": "gripper"}))
                print("POST /api/calibration/beams: " + ", ".join(
                    f"beam {n} angle error {b['angle_error_mrad']:+.3f} mrad" for n, b in cal["beams"].items()))

                r = c.post("/api/insertions", json={"hole": args.hole})
                job = check(r)
                print(f"POST /api/insertions: {r.status_code} {r.reason_phrase}, Location: {r.headers['location']}")
                t0 = time.monotonic()
                job = wait_for_job(c, r.headers["location"])
                print(f"  job {job['job_id']}: {job['status']} after {time.monotonic() - t0:.2f} s wall")
                if job["status"] != "succeeded":
                    sys.exit(f"the insertion job {job['status']}: {job['error']}")

                res = job["result"]
                out = res["outcome"]
                verdict = "inserted" if out["inserted"] else f"NOT inserted ({out['declined'] or 'missed'})"
                print(f"\nhole {res['hole']}: {verdict}: true radial miss {out['radial_error_um']:.2f} um "
                      f"against a {out['margin_um']:.1f} um margin")
                for what in ("sniffer", "hole", "peg"):
                    e = res[f"{what}_estimate"]
                    print(f"  {what:8} estimate ({e['estimate']['x_mm']:.4f}, {e['estimate']['y_mm']:.4f}) mm, "
                          f"truth ({e['truth']['x_mm']:.4f}, {e['truth']['y_mm']:.4f}) mm, "
                          f"error {e['error_um']['radial']:.2f} um")
                cyc = res["cycle_s"]
                print(f"  cycle {cyc['total']:.2f} s simulated: sniffing {cyc['sniffing']:.2f}, "
                      f"localization {cyc['localization']:.2f}, transport {cyc['transport']:.2f}, "
                      f"wait {cyc['wait']:.2f}")

                again = c.post("/api/insertions", json={"hole": args.hole})
                problem = again.json()
                print(f"\nPOST /api/insertions again: {again.status_code} ({again.headers['content-type']}): "
                      f"{problem['title']}: {problem['detail']}")
        print(f"\nserver stopped with SIGINT: exit status {server.returncode}")


if __name__ == "__main__":
    main()
