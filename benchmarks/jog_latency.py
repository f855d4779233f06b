"""Jog round-trip latency through a real uvicorn on loopback, instant mode.

Starts `python -m server` in its own process (instant time, no viewer, a
throw-away data folder), then times N jog requests over one keep-alive HTTP
connection: each is a full round trip (request, validation, the cell's worker
thread, the events and their recording, the response). Prints p50, p90, p99
and max in ms; the target is p99 < 10 ms.

With `--during-campaign T`, the same while a campaign job of T trials (paper-1993) runs on
the server (POST /api/campaigns, started after the warm-up; the jogs stop when
it ends): what an operator's jog costs while an engineer's campaign runs.

    .venv/bin/python benchmarks/jog_latency.py            # 1000 jogs
    .venv/bin/python benchmarks/jog_latency.py -n 5000
    .venv/bin/python benchmarks/jog_latency.py --during-campaign 200000
"""

from __future__ import annotations

import argparse
import signal
import statistics
import subprocess
import sys
import tempfile
import time

import httpx
import served  # (this folder)
from served import REPO

TARGET_P99_MS = 10.0


def start_server(data_dir: str) -> tuple[subprocess.Popen, str]:
    """`python -m server` from this checkout: the process and the API's base URL."""
    proc, base, _ = served.start_server(REPO, data_dir)
    return proc, base


def percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    k = (len(s) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def start_campaign(c: httpx.Client, trials: int) -> str:
    """POST a campaign of paper-1993 (its three rows, trials / 3 each); its job's URL once it runs."""
    r = c.post("/api/campaigns", json={"scenario": "paper-1993", "trials": trials // 3, "seed": 1})
    if r.status_code != 202:
        raise SystemExit(f"the campaign was not accepted: {r.status_code} {r.text}")
    url = r.headers["Location"]
    while c.get(url).json()["status"] == "queued":
        time.sleep(0.01)
    return url


def finish_campaign(c: httpx.Client, url: str) -> str:
    """Wait for the campaign job to end; how it went, as a phrase."""
    t0 = time.monotonic()
    while (job := c.get(url).json())["status"] in ("queued", "running"):
        if time.monotonic() - t0 > 600:
            raise SystemExit("the campaign did not end in 10 min")
        time.sleep(0.1)
    if job["status"] != "succeeded":
        raise SystemExit(f"the campaign job {job['status']}: {job.get('error')}")
    took = job["elapsed_s"]
    trials = 3 * job["params"]["trials"]
    return f"{trials} trials in {took:.1f} s, {trials / took:.0f} trials/s"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=1000, help="timed jogs (default 1000; at most 100000)")
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--during-campaign", type=int, default=0, metavar="TRIALS",
                    help="time the jogs while a campaign job of TRIALS trials of paper-1993 runs")
    args = ap.parse_args()
    n = max(10, min(args.n, 100_000))
    if args.during_campaign and not 16_000 <= args.during_campaign <= 1_000_000:
        ap.error("--during-campaign: 16000 to 1000000 trials")
    with tempfile.TemporaryDirectory(prefix="workcell-bench-") as tmp:
        proc, base = start_server(tmp)
        try:
            with httpx.Client(base_url=base, timeout=10.0) as c:
                def jog(i: int) -> None:
                    r = c.post("/api/modules/gripper/jog", json={"dx_mm": 1.0 if i % 2 == 0 else -1.0})
                    if r.status_code != 200:
                        raise SystemExit(f"jog failed: {r.status_code} {r.text}")
                for i in range(args.warmup):
                    jog(i)
                job = start_campaign(c, args.during_campaign) if args.during_campaign else None
                lat = []
                for i in range(n):
                    t0 = time.perf_counter()
                    jog(i)
                    lat.append((time.perf_counter() - t0) * 1e3)
                    if job is not None and i % 50 == 49 and c.get(job).json()["status"] != "running":
                        break
                campaign = finish_campaign(c, job) if job is not None else None
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(10)
            proc.stdout.close()
    p50, p90, p99 = (percentile(lat, q) for q in (0.5, 0.9, 0.99))
    during = f", during a campaign ({campaign})" if campaign else ""
    print(f"jog round trip over loopback, instant mode, {len(lat)} requests after {args.warmup} warm-up{during}:")
    print(f"  p50 {p50:.2f} ms   p90 {p90:.2f} ms   p99 {p99:.2f} ms   max {max(lat):.2f} ms   "
          f"mean {statistics.fmean(lat):.2f} ms")
    ok = p99 < TARGET_P99_MS
    print(f"  target p99 < {TARGET_P99_MS:g} ms: {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
