"""The e-stop's round trip while 50 clients send 1 MB bodies, through a real
uvicorn on loopback (the safety issue's item 7), and a jog's beside it.

Starts `python -m server` (instant time, no viewer, a throw-away data folder,
the default 1 MB body limit). 50 threads each post 1 MB JSON bodies in a loop
(to the jog route, which reads and refuses them: an unknown field), while the
main thread times `POST /api/estop` then `POST /api/estop/release` pairs, and
then jogs, under that load. Prints p50, p99 and max in ms of each, and the
load's request rate; the target is an e-stop p99 under 50 ms. The load is
bounded in count and time and stops by itself.

    .venv/bin/python benchmarks/estop_under_load.py            # 200 e-stops, 200 jogs
    .venv/bin/python benchmarks/estop_under_load.py -n 500 --clients 20
"""

from __future__ import annotations

import argparse
import signal
import tempfile
import threading
import time

import httpx
from jog_latency import percentile, start_server  # (this folder)

TARGET_P99_MS = 50.0
BODY_BYTES = 1_000_000
MAX_LOAD_S = 120.0


def load(base: str, stop: threading.Event, sent: list[int]) -> None:
    body = b'{"dx_mm": 0.0, "pad": "' + b"x" * (BODY_BYTES - 32) + b'"}'
    deadline = time.monotonic() + MAX_LOAD_S
    with httpx.Client(base_url=base, timeout=30.0) as c:
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                c.post("/api/modules/gripper/jog", content=body, headers={"Content-Type": "application/json"})
                sent[0] += 1
            except httpx.HTTPError:
                time.sleep(0.01)


def timed(n: int, call, after=None) -> list[float]:
    """Round trips (ms) of `call(i)`, n times; `after(i)` runs untimed between them."""
    out = []
    for i in range(n):
        t0 = time.perf_counter()
        call(i)
        out.append((time.perf_counter() - t0) * 1e3)
        if after is not None:
            after(i)
    return out


def stats(name: str, ms: list[float]) -> str:
    return (f"{name:<28} p50 {percentile(ms, 0.5):7.2f} ms   p99 {percentile(ms, 0.99):7.2f} ms   "
            f"max {max(ms):7.2f} ms   ({len(ms)} round trips)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=200, help="timed e-stops, and jogs (default 200 each; at most 5000)")
    ap.add_argument("--clients", type=int, default=50, help="clients sending 1 MB bodies (default 50; at most 200)")
    args = ap.parse_args()
    n, k = max(10, min(args.n, 5000)), max(1, min(args.clients, 200))
    with tempfile.TemporaryDirectory(prefix="workcell-bench-") as tmp:
        proc, base = start_server(tmp)
        stop, sent, threads = threading.Event(), [0], []
        try:
            with httpx.Client(base_url=base, timeout=30.0) as c:

                def estop(i: int) -> None:
                    r = c.post("/api/estop")
                    if r.status_code != 200:
                        raise SystemExit(f"e-stop failed: {r.status_code} {r.text[:200]}")

                def release(i: int) -> None:
                    c.post("/api/estop/release")

                def jog(i: int) -> None:
                    r = c.post("/api/modules/gripper/jog", json={"dx_mm": 1.0 if i % 2 == 0 else -1.0})
                    if r.status_code != 200:
                        raise SystemExit(f"jog failed: {r.status_code} {r.text[:200]}")

                quiet = timed(n, estop, release)
                quiet_jogs = timed(n, jog)
                for _ in range(k):
                    t = threading.Thread(target=load, args=(base, stop, sent), daemon=True)
                    t.start()
                    threads.append(t)
                time.sleep(1.0)  # the load under way
                t0, s0 = time.monotonic(), sent[0]
                stops = timed(n, estop, release)
                jogs = timed(n, jog)
                rate = (sent[0] - s0) / (time.monotonic() - t0)
        finally:
            stop.set()
            for t in threads:
                t.join(35)
            proc.send_signal(signal.SIGTERM)
            proc.wait(10)
    print(f"server at {base}; load: {k} clients posting {BODY_BYTES / 1e6:.0f} MB bodies, {rate:.0f} bodies/s")
    print(stats("e-stop, idle", quiet))
    print(stats("jog, idle", quiet_jogs))
    print(stats("e-stop, loaded", stops))
    print(stats("jog, loaded", jogs))
    p99 = percentile(stops, 0.99)
    print(f"e-stop p99 under load {p99:.2f} ms against a target of {TARGET_P99_MS:.0f} ms: "
          f"{'met' if p99 < TARGET_P99_MS else 'NOT met'}; loaded/idle p99 ratio "
          f"{p99 / percentile(quiet, 0.99):.1f} (one run)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
