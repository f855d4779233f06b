"""A soak: mixed traffic against a real server on loopback for `--minutes`
(default 30); does its memory or its latency creep?

Starts `python -m server` (instant time, no viewer, a throw-away data folder)
from `--server-root` (default: this checkout) and sends, at fixed rates, from
threads of this process: 4 clients jogging the gripper (0.1 mm steps, one
every 50 ms each), 2 reading GET /api/cell (every 100 ms), 1 reading GET
/api/jobs (every 500 ms), 4 event-stream readers, a campaign of 1 trial every
2 s and one of 100 trials per row every 30 s, a cell reset, beam calibration
and insertion every 15 s, and an e-stop (the stop line if the server has one,
else the API) and its release every 30 s. Every 10 s it samples the server
process's RSS (VmRSS in /proc/PID/status; the campaign worker processes are
not counted) and the host's load average. It writes a CSV of the samples, one
of each minute's request figures, and a plot (matplotlib, Agg), and prints the
RSS growth over the last 10 minutes (target < 2%) and the drift of the p99 of
the requests other than the e-stop's between the first 10 minutes and the
last 10 (target < 20%). Everything stops by itself at the end.

    .venv/bin/python benchmarks/soak.py                      # 30 minutes, docs/soak.png, docs/soak*.csv
    .venv/bin/python benchmarks/soak.py --minutes 2 --out /tmp/soak
"""

from __future__ import annotations

import argparse
import csv
import http.client
import json
import os
import socket
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import httpx
from estop_under_load import hostport, percentile, remember_jobs  # (this folder)
from served import REPO, rss_mb, start_server, stop_server

TARGET_RSS_GROWTH_PCT = 2.0
TARGET_P99_DRIFT_PCT = 20.0
SAMPLE_S = 10.0


class Traffic:
    """The soak's clients; each request's (wall time, ms, what, status) kept."""

    def __init__(self, base: str, estop_port: int | None, end: float):
        self.base, self.estop_port, self.end = base, estop_port, end
        self.lock = threading.Lock()
        self.requests: list[tuple[float, float, str, int]] = []
        self.estops: list[tuple[float, float]] = []
        self.sse_bytes = [0]
        self.threads: list[threading.Thread] = []

    def record(self, what: str, t0: float, status: int) -> None:
        with self.lock:
            self.requests.append((time.time(), (time.perf_counter() - t0) * 1e3, what, status))

    def every(self, period: float, fn) -> None:
        """Call fn(client, i) every `period` s (phase-locked: a slow call does not shift the next) until the end."""
        def run() -> None:
            with httpx.Client(base_url=self.base, timeout=30.0) as c:
                i, nxt = 0, time.monotonic()
                while (now := time.monotonic()) < self.end:
                    if now < nxt:
                        time.sleep(min(nxt - now, self.end - now))
                        continue
                    nxt += period
                    if nxt < now:  # fell behind: the next at its slot, none sent twice
                        nxt = now + period
                    try:
                        fn(c, i)
                    except httpx.HTTPError as err:
                        self.record(f"error {type(err).__name__}", time.perf_counter(), 0)
                    i += 1
        t = threading.Thread(target=run, daemon=True)
        self.threads.append(t)

    def timed(self, c: httpx.Client, what: str, method: str, path: str, **kw) -> httpx.Response:
        t0 = time.perf_counter()
        r = c.request(method, path, **kw)
        self.record(what, t0, r.status_code)
        return r

    def jog(self, c, i):
        self.timed(c, "jog", "POST", "/api/modules/gripper/jog", json={"dx_mm": 0.1 if i % 2 else -0.1})

    def cell(self, c, i):
        self.timed(c, "cell", "GET", "/api/cell")

    def jobs(self, c, i):
        self.timed(c, "jobs", "GET", "/api/jobs")

    def small_campaign(self, c, i):
        self.timed(c, "campaign", "POST", "/api/campaigns", json={"scenario": "paper-1993", "trials": 1, "seed": i})

    def campaign(self, c, i):
        self.timed(c, "campaign", "POST", "/api/campaigns", json={"scenario": "paper-1993", "trials": 100,
                                                                  "seed": i})

    def insertion(self, c, i):
        self.timed(c, "reset", "POST", "/api/cell/reset", json={})
        self.timed(c, "calibrate", "POST", "/api/calibration/beams", json={})
        self.timed(c, "insertion", "POST", "/api/insertions", json={"hole": 1})

    def estop(self, c, i):
        t0 = time.perf_counter()
        if self.estop_port:
            h, _ = hostport(self.base)
            conn = http.client.HTTPConnection(h, self.estop_port, timeout=10)
            try:
                conn.request("POST", "/api/estop", body=b"", headers={"Content-Length": "0"})
                conn.getresponse().read()
            except (OSError, http.client.HTTPException):
                pass
            finally:
                conn.close()
        else:
            c.post("/api/estop")
        with self.lock:
            self.estops.append((time.time(), (time.perf_counter() - t0) * 1e3))
        time.sleep(0.2)
        c.post("/api/estop/release")

    def sse(self) -> None:
        h, p = hostport(self.base)

        def run() -> None:
            while time.monotonic() < self.end:
                try:
                    with socket.create_connection((h, p), timeout=5) as s:
                        s.sendall(f"GET /api/events HTTP/1.1\r\nHost: {h}:{p}\r\n\r\n".encode())
                        s.settimeout(1.0)
                        while time.monotonic() < self.end:
                            try:
                                data = s.recv(1 << 16)
                            except TimeoutError:
                                continue
                            if not data:
                                break
                            self.sse_bytes[0] += len(data)
                except OSError:
                    time.sleep(0.5)
        self.threads.append(threading.Thread(target=run, daemon=True))

    def start(self) -> None:
        for _ in range(4):
            self.every(0.05, self.jog)
        for _ in range(2):
            self.every(0.1, self.cell)
        self.every(0.5, self.jobs)
        self.every(2.0, self.small_campaign)
        self.every(30.0, self.campaign)
        self.every(15.0, self.insertion)
        self.every(30.0, self.estop)
        for _ in range(4):
            self.sse()
        for t in self.threads:
            t.start()


def loadavg() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="how long (default 30; 1 to 240)")
    ap.add_argument("--server-root", type=Path, default=REPO, help="the checkout whose server runs (default: this)")
    ap.add_argument("--out", type=Path, default=REPO / "docs", help="where soak.png and the CSVs go (default docs/)")
    ap.add_argument("--prefill-jobs", type=int, default=0, metavar="N",
                    help="first make the server remember N finished jobs (1,000: its job store full from the start, "
                         "so that its filling is not counted as growth; default 0)")
    args = ap.parse_args()
    minutes = max(1.0, min(args.minutes, 240.0))
    window = min(10.0, minutes / 3)  # the first and last windows compared (10 min in a 30-min soak)
    args.out.mkdir(parents=True, exist_ok=True)
    root = args.server_root.resolve()
    rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()
    print(f"host: {os.cpu_count()} cores, load average {Path('/proc/loadavg').read_text().split()[:3]}; "
          f"server code {root} at {rev or '?'}; {minutes:g} minutes", flush=True)
    samples: list[tuple[float, float, float]] = []
    with tempfile.TemporaryDirectory(prefix="workcell-soak-") as tmp:
        proc, base, lines = start_server(root, tmp)
        try:
            estop_port = httpx.get(base + "/api/health", timeout=10).json().get("estop_port")
            if args.prefill_jobs > 0:
                print("  " + remember_jobs(base, args.prefill_jobs), flush=True)
            t_start = time.time()
            end = time.monotonic() + minutes * 60
            traffic = Traffic(base, estop_port, end)
            traffic.start()
            while (left := end - time.monotonic()) > 0:
                samples.append((time.time() - t_start, rss_mb(proc.pid), loadavg()))
                if len(samples) % 6 == 1:
                    with traffic.lock:
                        n = len(traffic.requests)
                    print(f"  {samples[-1][0] / 60:5.1f} min: RSS {samples[-1][1]:.1f} MB, {n} requests, "
                          f"load {samples[-1][2]:.2f}", flush=True)
                time.sleep(min(SAMPLE_S, left))
            samples.append((time.time() - t_start, rss_mb(proc.pid), loadavg()))
            for t in traffic.threads:
                t.join(35)
            health = httpx.get(base + "/api/health", timeout=30).json()
        finally:
            stop_server(proc)

    raw = {"minutes": minutes, "window": window, "t_start": t_start, "samples": samples,
           "requests": traffic.requests, "estops": traffic.estops, "sse_bytes": traffic.sse_bytes[0],
           "health": health, "lines": lines}
    (Path(tempfile.gettempdir()) / "workcell-soak-raw.json").write_text(json.dumps(raw))  # to re-plot, if need be
    report(raw, args.out)
    return 0


def report(raw: dict, out: Path) -> None:
    """The CSVs, the plot and the figures, from what the soak kept."""
    minutes, window, t_start, samples = raw["minutes"], raw["window"], raw["t_start"], raw["samples"]
    health, lines, estops = raw["health"], raw["lines"], raw["estops"]
    reqs = [(t - t_start, ms, what, st) for t, ms, what, st in raw["requests"]]
    answered = [x for x in reqs if x[3]]  # (a request that raised has no latency)
    n_min = int(minutes + 0.999)
    per_min = []
    for m in range(n_min):
        ms = [x[1] for x in answered if m * 60 <= x[0] < (m + 1) * 60]
        es = [ms_ for t, ms_ in raw["estops"] if m * 60 <= t - t_start < (m + 1) * 60]
        per_min.append((m, len(ms), percentile(ms, 0.5), percentile(ms, 0.99), max(es, default=float("nan"))))
    with open(out / "soak.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "rss_mb", "loadavg_1min"])
        w.writerows([(round(t, 1), round(r, 2), la) for t, r, la in samples])
    with open(out / "soak-minutes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["minute", "requests", "p50_ms", "p99_ms", "estop_max_ms"])
        w.writerows([(m, k, round(a, 2), round(b, 2), round(e, 2)) for m, k, a, b, e in per_min])

    total = minutes * 60
    t_cut = total - window * 60
    before = [r for t, r, _ in samples if t <= t_cut]
    rss_a, rss_b = (before[-1] if before else samples[0][1]), samples[-1][1]
    growth = (rss_b - rss_a) / rss_a * 100
    first = [x[1] for x in answered if x[0] < window * 60]
    last = [x[1] for x in answered if x[0] >= t_cut]
    p99_a, p99_b = percentile(first, 0.99), percentile(last, 0.99)
    drift = (p99_b - p99_a) / p99_a * 100
    bad = sum(1 for x in reqs if x[3] == 0 or x[3] >= 500)
    kinds: dict[str, int] = {}
    for x in reqs:
        kinds[x[2]] = kinds.get(x[2], 0) + 1

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    a1.plot([t / 60 for t, _, _ in samples], [r for _, r, _ in samples], color="tab:blue")
    a1.set_ylabel("server RSS (MB)")
    a1.axvline(t_cut / 60, color="grey", lw=0.8, ls="--")
    a1.set_title(f"soak, {minutes:g} min of mixed traffic: RSS {growth:+.2f}% over the last {window:g} min, "
                 f"p99 drift {drift:+.1f}%", fontsize=10)
    a2.plot([m + 0.5 for m, *_ in per_min], [p for *_, p, _ in per_min], marker="o", ms=3, color="tab:red",
            label="p99, requests but the e-stop")
    a2.plot([m + 0.5 for m, *_ in per_min], [p for _, _, p, _, _ in per_min], marker="o", ms=3, color="tab:green",
            label="p50")
    a2.set_ylabel("ms, per minute")
    a2.set_xlabel("minutes")
    a2.set_ylim(bottom=0)
    a2.legend(fontsize=8)
    ax3 = a2.twinx()
    ax3.plot([t / 60 for t, _, _ in samples], [la for _, _, la in samples], color="grey", lw=0.7, alpha=0.6)
    ax3.set_ylabel("host load average", color="grey")
    ax3.set_ylim(bottom=0)
    fig.tight_layout()
    fig.savefig(out / "soak.png", dpi=110)

    print(f"\n{len(reqs)} requests ({', '.join(f'{k} {v}' for k, v in sorted(kinds.items()))}), {bad} failed or 5xx; "
          f"{len(estops)} e-stops (max {max((e for _, e in estops), default=float('nan')):.1f} ms); "
          f"{raw['sse_bytes'] / 1e6:.1f} MB streamed")
    print(f"RSS: {samples[0][1]:.1f} MB at start, {rss_a:.1f} MB at {t_cut / 60:.0f} min, {rss_b:.1f} MB at the "
          f"end: {growth:+.2f}% over the last {window:g} min (target < {TARGET_RSS_GROWTH_PCT:g}%: "
          f"{'met' if growth < TARGET_RSS_GROWTH_PCT else 'NOT met'})")
    print(f"p99 of the other requests: {p99_a:.1f} ms in the first {window:g} min, {p99_b:.1f} ms in the last: "
          f"drift {drift:+.1f}% (target < {TARGET_P99_DRIFT_PCT:g}%: "
          f"{'met' if abs(drift) < TARGET_P99_DRIFT_PCT else 'NOT met'})")
    print(f"load average: {min(la for *_, la in samples):.2f} to {max(la for *_, la in samples):.2f} "
          f"(mean {sum(la for *_, la in samples) / len(samples):.2f}) on {os.cpu_count()} cores")
    print(f"loop lag: worst {health.get('loop_lag', {}).get('worst_ms')} ms; server output {len(lines)} lines, "
          f"{sum(1 for x in lines if 'Traceback' in x or 'ERROR' in x)} with ERROR or a traceback")
    print(f"wrote {out / 'soak.png'}, {out / 'soak.csv'}, {out / 'soak-minutes.csv'}")


if __name__ == "__main__":
    raise SystemExit(main())
