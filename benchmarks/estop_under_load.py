"""The e-stop's round trip, and the cut in the event stream, under each load of
issue 29 alone and then all together, through a real server on loopback.

Starts `python -m server` (instant time, no viewer, a throw-away data folder,
the server's defaults otherwise) from `--server-root` (default: this checkout;
another checkout or worktree runs its own code with this interpreter). It
first makes the server remember 1,000 jobs (campaigns of 1 trial, submitted
in waves under the queue's limit of 64), then runs each case: a load started
in processes of its own (so that this process only measures), N e-stops
timed through the stop line (`POST http://127.0.0.1:ESTOP_PORT/api/estop`,
a new connection each, as a stop button would), N through the main API
(`POST /api/estop` on one kept-alive connection, as the console's) and N
through the main API on a new connection each, each followed by an untimed
release on the main API. "Cut" is the wall time from sending an e-stop to a
dedicated event-stream reader of this process receiving the `estop` event
with `engaged: true`. An e-stop with no answer within `--timeout` counts as
timed out. Every load is bounded in count and time and stops by itself; every
address is a loopback one.

The loads (`--cases`, in this order; `all` is every load at once):

    body      50 clients posting 1 MB bodies to the jog route (refused: an unknown field)
    sse       1,000 event-stream readers (GET /api/events), each reading all it is sent
    jobs      4 clients polling GET /api/jobs (as a client asks it: no query) with 1,000 jobs remembered
    jog       50 clients jogging the gripper by 0.1 mm steps (instant time scale)
    campaign  one campaign of 1,000,000 trials per row (paper-1993: 3 rows), cancelled after the case
    idle      20,000 half-sent requests to the API's port, held, re-opened when the server closes them
              (at most 2,000 re-opens/s), from 4 processes and source addresses 127.0.0.10-13
    sweep     the largest sweep the limits allow: 100 x 100 points x 100 trials (1,000,000 trials),
              the first kept running, more submitted and cancelled meanwhile (each is checked point by point)

    .venv/bin/python benchmarks/estop_under_load.py                       # every case, 100 e-stops per way
    .venv/bin/python benchmarks/estop_under_load.py --cases jobs,all -n 50
    .venv/bin/python benchmarks/estop_under_load.py --server-root /tmp/old-main   # older code (no stop line)
"""

from __future__ import annotations

import argparse
import asyncio
import http.client
import json
import multiprocessing as mp
import os
import queue
import resource
import selectors
import socket
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import httpx
from served import REPO, rss_mb, start_server, stop_server  # (this folder)

TARGET_P99_MS = 20.0
BODY_BYTES = 1_000_000
JOBS_REMEMBERED = 1000
CASE_BUDGET_S = 90.0      # the e-stops of one case stop after this (the loads' own bound adds a margin)
LOAD_MARGIN_S = 60.0      # a load ends by itself this long after its case's budget, if it is not stopped first
SWEEP = {"scenario": "paper-1993", "trials": 100,
         "vary": ["hole.clearance_um=10:40:100", "crossbeam.latency_max_us=50:150:100"]}
IDLE_TOTAL, IDLE_PROCS, IDLE_REOPEN_PER_S = 20_000, 4, 2000
PARTIAL = b"GET /api/cell HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Half-Sent: "


# ---- figures ---------------------------------------------------------------------------------------

def percentile(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    s = sorted(xs)
    k = (len(s) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def raise_nofile() -> int:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < hard:
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    return hard


# ---- the loads: each runs in a process of its own until `stop` is set or its deadline passes --------------

def load_body(base: str, stop, ready, out, seconds: float) -> None:
    """50 clients posting 1 MB bodies to the jog route (each read and refused)."""
    body = b'{"dx_mm": 0.0, "pad": "' + b"x" * (BODY_BYTES - 32) + b'"}'
    deadline, sent = time.monotonic() + seconds, [0]

    def client() -> None:
        with httpx.Client(base_url=base, timeout=30.0) as c:
            while not stop.is_set() and time.monotonic() < deadline:
                try:
                    c.post("/api/modules/gripper/jog", content=body, headers={"Content-Type": "application/json"})
                    sent[0] += 1
                except httpx.HTTPError:
                    time.sleep(0.01)
    run_threads(client, 50, stop, ready, deadline)
    out.put(("body", f"{sent[0]} bodies of 1 MB"))


def load_sse(base: str, stop, ready, out, seconds: float, readers: int = 1000) -> None:
    """1,000 event-stream readers, each reading all it is sent (re-connecting if dropped or refused)."""
    raise_nofile()
    host, port = hostport(base)
    deadline = time.monotonic() + seconds
    got, connected, refused = [0], [0], [0]

    async def reader() -> None:
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                r, w = await asyncio.open_connection(host, port)
                w.write(f"GET /api/events HTTP/1.1\r\nHost: {host}:{port}\r\nAccept: text/event-stream\r\n\r\n"
                        .encode())
                head = await r.read(65536)
                if not head.startswith(b"HTTP/1.1 200"):
                    refused[0] += 1
                    w.close()
                    await asyncio.sleep(1.0)
                    continue
                connected[0] += 1
                got[0] += len(head)
                while not stop.is_set() and time.monotonic() < deadline:
                    try:
                        data = await asyncio.wait_for(r.read(65536), 0.5)
                    except TimeoutError:
                        continue
                    if not data:
                        break
                    got[0] += len(data)
                w.close()
            except OSError:
                await asyncio.sleep(0.2)

    async def main() -> None:
        tasks = [asyncio.create_task(reader()) for _ in range(readers)]
        while connected[0] < readers and time.monotonic() < deadline and not stop.is_set():
            await asyncio.sleep(0.1)
        ready.set()
        await asyncio.gather(*tasks)
    asyncio.run(main())
    out.put(("sse", f"{connected[0]} streams opened ({refused[0]} refused), {got[0] / 1e6:.1f} MB read"))


def load_jobs(base: str, stop, ready, out, seconds: float) -> None:
    """4 clients polling GET /api/jobs (no query: the server's default page)."""
    deadline, n, size, ms = time.monotonic() + seconds, [0], [0], []

    def client() -> None:
        with httpx.Client(base_url=base, timeout=60.0) as c:
            while not stop.is_set() and time.monotonic() < deadline:
                t0 = time.perf_counter()
                try:
                    r = c.get("/api/jobs")
                except httpx.HTTPError:
                    time.sleep(0.05)
                    continue
                ms.append((time.perf_counter() - t0) * 1e3)
                n[0] += 1
                size[0] = len(r.content)
    run_threads(client, 4, stop, ready, deadline)
    out.put(("jobs", f"{n[0]} listings of {size[0] / 1e3:.0f} kB, p50 {percentile(ms, 0.5):.0f} ms"))


def load_jog(base: str, stop, ready, out, seconds: float) -> None:
    """50 clients jogging the gripper by 0.1 mm steps, back and forth."""
    deadline, ok, other, ms = time.monotonic() + seconds, [0], [0], []

    def client() -> None:
        i = 0
        with httpx.Client(base_url=base, timeout=30.0) as c:
            while not stop.is_set() and time.monotonic() < deadline:
                i += 1
                t0 = time.perf_counter()
                try:
                    r = c.post("/api/modules/gripper/jog", json={"dx_mm": 0.1 if i % 2 else -0.1})
                except httpx.HTTPError:
                    time.sleep(0.05)
                    continue
                if r.status_code == 200:
                    ok[0] += 1
                    ms.append((time.perf_counter() - t0) * 1e3)
                else:
                    other[0] += 1  # 409 while the e-stop is engaged, mostly
    run_threads(client, 50, stop, ready, deadline)
    out.put(("jog", f"{ok[0]} jogs (p50 {percentile(ms, 0.5):.0f} ms, p99 {percentile(ms, 0.99):.0f} ms), "
                    f"{other[0]} refused"))


def load_campaign(base: str, stop, ready, out, seconds: float) -> None:
    """One campaign of 1,000,000 trials per row, cancelled when the case ends."""
    deadline = time.monotonic() + seconds
    with httpx.Client(base_url=base, timeout=120.0) as c:
        r = c.post("/api/campaigns", json={"scenario": "paper-1993", "trials": 1_000_000, "seed": 1})
        if r.status_code != 202:
            ready.set()
            out.put(("campaign", f"not accepted: {r.status_code} {r.text[:120]}"))
            return
        url = r.headers["Location"]
        t0 = time.monotonic()
        while c.get(url).json()["status"] == "queued" and time.monotonic() < deadline:
            time.sleep(0.05)
        ready.set()
        while not stop.is_set() and time.monotonic() < deadline:
            time.sleep(0.2)
        job = c.get(url).json()
        c.delete(url)
    out.put(("campaign", f"{job['status']} after {time.monotonic() - t0:.0f} s, progress {job.get('progress')}"))


def load_idle(base: str, stop, ready, out, seconds: float) -> None:
    """20,000 half-sent requests, held by 4 processes (5,000 descriptors each)."""
    ctx = mp.get_context("spawn")
    counts = ctx.Queue()
    each = IDLE_TOTAL // IDLE_PROCS
    readies = [ctx.Event() for _ in range(IDLE_PROCS)]
    procs = [ctx.Process(target=idle_worker, args=(base, each, f"127.0.0.{10 + i}", stop, readies[i], counts,
                                                   seconds, IDLE_REOPEN_PER_S / IDLE_PROCS), daemon=True)
             for i in range(IDLE_PROCS)]
    for p in procs:
        p.start()
    for e in readies:
        e.wait(30)
    ready.set()
    for p in procs:
        p.join(seconds + 10)
        if p.is_alive():
            p.kill()
    tot: dict[str, int] = {}
    while True:
        try:
            for k, v in counts.get(timeout=0.5).items():
                tot[k] = tot.get(k, 0) + v
        except queue.Empty:
            break
    out.put(("idle", f"{tot.get('opened', 0)} opened (peak held {tot.get('peak', 0)}), "
                     f"{tot.get('refused', 0)} answered 503, {tot.get('closed', 0)} closed by the server, "
                     f"{tot.get('failed', 0)} connects failed"))


def idle_worker(base: str, target: int, source: str, stop, ready, counts, seconds: float, reopen_per_s: float):
    """Hold `target` half-sent requests from `source`; re-open (at most `reopen_per_s`) those the server closes."""
    raise_nofile()
    host, port = hostport(base)
    sel = selectors.DefaultSelector()
    deadline = time.monotonic() + seconds
    c = {"opened": 0, "refused": 0, "closed": 0, "failed": 0, "peak": 0}
    held = 0
    budget, last = float(target), time.monotonic()  # the first `target` opens at once, then the rate

    def open_one() -> None:
        nonlocal held
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_IP, 24, 1)  # IP_BIND_ADDRESS_NO_PORT: the port chosen at connect, per peer
        s.bind((source, 0))
        s.setblocking(False)
        err = s.connect_ex((host, port))
        if err not in (0, 115):  # EINPROGRESS
            s.close()
            c["failed"] += 1
            return
        sel.register(s, selectors.EVENT_WRITE, "connecting")
        held += 1

    while not stop.is_set() and time.monotonic() < deadline:
        now = time.monotonic()
        budget = min(budget + (now - last) * reopen_per_s, float(target))
        last = now
        while held < target and budget >= 1:
            budget -= 1
            try:
                open_one()
            except OSError:
                c["failed"] += 1
                break
        c["peak"] = max(c["peak"], held)
        if held >= target:
            ready.set()
        for key, _ in sel.select(0.05):
            s = key.fileobj
            if key.data == "connecting":
                if s.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR):
                    c["failed"] += 1
                else:
                    try:
                        s.send(PARTIAL)
                        c["opened"] += 1
                        sel.modify(s, selectors.EVENT_READ, "held")
                        continue
                    except OSError:
                        c["failed"] += 1
            else:
                try:
                    data = s.recv(4096)
                except OSError:
                    data = b""
                c["refused" if data.startswith(b"HTTP/1.1 503") else "closed"] += 1
            sel.unregister(s)
            s.close()
            held -= 1
    ready.set()
    for key in list(sel.get_map().values()):
        key.fileobj.close()
    counts.put(c)


def load_sweep(base: str, stop, ready, out, seconds: float) -> None:
    """The largest sweep the limits allow, kept running; more submitted (and each cancelled) meanwhile."""
    deadline, took, first, other = time.monotonic() + seconds, [], None, 0
    with httpx.Client(base_url=base, timeout=seconds) as c:
        while not stop.is_set() and time.monotonic() < deadline:
            t0 = time.perf_counter()
            try:
                r = c.post("/api/sweeps", json=SWEEP)
            except httpx.HTTPError:
                other += 1
                continue
            took.append(time.perf_counter() - t0)
            ready.set()
            if r.status_code != 202:
                other += 1
                time.sleep(0.5)
                continue
            if first is None:
                first = r.headers["Location"]
            else:
                c.delete(r.headers["Location"])
        if first is not None:
            job = c.get(first).json()
            c.delete(first)
    ready.set()
    out.put(("sweep", f"{len(took)} sweeps submitted (the answer in {percentile(took, 0.5):.1f} s at p50), "
                      f"{other} not accepted; the first: "
                      f"{job['status'] if first else 'none'}, progress {job.get('progress') if first else '-'}"))


LOADS = {"body": load_body, "sse": load_sse, "jobs": load_jobs, "jog": load_jog, "campaign": load_campaign,
         "idle": load_idle, "sweep": load_sweep}


def run_threads(fn, k: int, stop, ready, deadline: float) -> None:
    threads = [threading.Thread(target=fn, daemon=True) for _ in range(k)]
    for t in threads:
        t.start()
    time.sleep(1.0)  # the load under way
    ready.set()
    for t in threads:
        t.join(max(0.0, deadline - time.monotonic()) + 35)


def hostport(base: str) -> tuple[str, int]:
    h, _, p = base.removeprefix("http://").rpartition(":")
    return h, int(p)


# ---- the measure -----------------------------------------------------------------------------------

class StreamWatch:
    """A dedicated reader of GET /api/events: the arrival time of each `estop` event, by `engaged`."""

    def __init__(self, base: str):
        self.host, self.port = hostport(base)
        self.arrivals: queue.Queue[tuple[float, bool]] = queue.Queue()
        self.alive = True
        self.events, self.connects = 0, 0
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        while self.alive:
            try:
                s = socket.create_connection((self.host, self.port), timeout=5)
                s.sendall(f"GET /api/events HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n\r\n".encode())
                s.settimeout(None)
                s.recv(1)  # the answer has begun: connected
                self.connects += 1
                buf = b""
                while self.alive:
                    data = s.recv(1 << 16)
                    if not data:
                        break
                    buf += data
                    *lines, buf = buf.split(b"\n")
                    for line in lines:
                        self.events += line.startswith(b"data: ")
                        if line.startswith(b"data: ") and b'"type":"estop"' in line:
                            t = time.perf_counter()
                            self.arrivals.put((t, bool(json.loads(line[6:]).get("engaged"))))
                s.close()
            except OSError:
                time.sleep(0.2)

    def drain(self) -> None:
        while not self.arrivals.empty():
            self.arrivals.get_nowait()

    def wait(self, engaged: bool, timeout: float) -> float | None:
        """The arrival time of the next estop event with this `engaged`, or None."""
        end = time.perf_counter() + timeout
        while (left := end - time.perf_counter()) > 0:
            try:
                t, e = self.arrivals.get(timeout=left)
            except queue.Empty:
                return None
            if e == engaged:
                return t
        return None


class Measure:
    """Times e-stops through the stop line (a new connection each) and the main API (one kept-alive
    connection), each followed by an untimed release; the cut seen by a StreamWatch."""

    def __init__(self, base: str, estop_port: int | None, timeout: float):
        self.host, self.port = hostport(base)
        self.estop_port, self.timeout = estop_port, timeout
        self.api: http.client.HTTPConnection | None = None
        self.watch = StreamWatch(base)

    def fresh_watch(self) -> None:
        """A new dedicated reader, once it is connected (the old one ends at its next read)."""
        self.watch.alive = False
        self.watch = StreamWatch(f"http://{self.host}:{self.port}")
        end = time.monotonic() + 10
        while self.watch.connects == 0 and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.2)

    def _post(self, conn: http.client.HTTPConnection, path: str) -> int:
        conn.request("POST", path, body=b"", headers={"Content-Length": "0"})
        r = conn.getresponse()
        r.read()
        return r.status

    def _api(self, path: str, timeout: float) -> int:
        for attempt in range(2):
            if self.api is None:
                self.api = http.client.HTTPConnection(self.host, self.port, timeout=timeout)
            self.api.timeout = timeout
            if self.api.sock is not None:
                self.api.sock.settimeout(timeout)
            try:
                return self._post(self.api, path)
            except (http.client.RemoteDisconnected, ConnectionResetError, BrokenPipeError):
                self.api.close()
                self.api = None  # the server closed the kept-alive connection: once more, on a new one
                if attempt:
                    raise
            except (OSError, http.client.HTTPException):
                self.api.close()
                self.api = None
                raise
        raise AssertionError

    def one(self, way: str) -> tuple[float | None, float | None, str | None]:
        """One e-stop by `way` ("line", "api" or "api-new": the API on a new connection): its round trip and
        cut (ms, None if none came), and a failure."""
        self.watch.drain()
        t0 = time.perf_counter()
        fail = None
        try:
            if way in ("line", "api-new"):
                port = self.estop_port if way == "line" else self.port
                conn = http.client.HTTPConnection(self.host, port, timeout=self.timeout)
                try:
                    status = self._post(conn, "/api/estop")
                finally:
                    conn.close()
            else:
                status = self._api("/api/estop", self.timeout)
            if status != 200:
                fail = f"HTTP {status}"
        except (OSError, http.client.HTTPException) as err:
            fail = "timed out" if isinstance(err, TimeoutError) else type(err).__name__
        rtt = (time.perf_counter() - t0) * 1e3 if fail is None else None
        seen = self.watch.wait(True, self.timeout if fail is None else 0.5)
        cut = (seen - t0) * 1e3 if seen is not None else None
        return rtt, cut, fail

    def release(self) -> None:
        try:
            self._api("/api/estop/release", 30.0)
        except (OSError, http.client.HTTPException):
            pass
        self.watch.wait(False, 5.0)  # the stream has passed the release: the next engaged is the next e-stop's

    def case(self, n: int, ways: list[str], budget_s: float) -> dict[str, dict]:
        res = {w: {"rtt": [], "cut": [], "fail": {}, "no_cut": 0} for w in ways}
        end = time.monotonic() + budget_s
        for _ in range(n):
            for w in ways:
                if time.monotonic() > end:
                    res[w]["fail"]["not sent (case budget)"] = res[w]["fail"].get("not sent (case budget)", 0) + 1
                    continue
                rtt, cut, fail = self.one(w)
                r = res[w]
                if fail is not None:
                    r["fail"][fail] = r["fail"].get(fail, 0) + 1
                else:
                    r["rtt"].append(rtt)
                if cut is not None:
                    r["cut"].append(cut)
                elif fail is None:
                    r["no_cut"] += 1
                self.release()
        return res


# ---- the cases -------------------------------------------------------------------------------------

def remember_jobs(base: str, n: int) -> str:
    """Make the server remember `n` finished jobs (campaigns of 1 trial, in waves under the queue's limit)."""
    t0 = time.monotonic()
    done = 0
    with httpx.Client(base_url=base, timeout=60.0) as c:
        while done < n and time.monotonic() - t0 < 600:
            urls = []
            while len(urls) < 60 and done + len(urls) < n:
                r = c.post("/api/campaigns", json={"scenario": "paper-1993", "trials": 1, "seed": done + len(urls)})
                if r.status_code == 429:
                    break
                if r.status_code != 202:
                    raise SystemExit(f"a campaign of 1 trial was not accepted: {r.status_code} {r.text[:200]}")
                urls.append(r.headers["Location"])
            for u in urls:
                while c.get(u).json()["status"] in ("queued", "running"):
                    time.sleep(0.02)
            done += len(urls)
        size = len(c.get("/api/jobs").content)
    return f"{done} jobs remembered in {time.monotonic() - t0:.0f} s; GET /api/jobs answers {size / 1e3:.0f} kB"


def run_case(name: str, loads: list[str], base: str, m: Measure, n: int, ways: list[str]) -> dict:
    ctx = mp.get_context("spawn")
    stop, out = ctx.Event(), ctx.Queue()
    seconds = CASE_BUDGET_S + LOAD_MARGIN_S
    procs, readies = [], []
    for ld in loads:
        ready = ctx.Event()
        p = ctx.Process(target=LOADS[ld], args=(base, stop, ready, out, seconds), name=f"load-{ld}")
        p.start()
        procs.append(p)
        readies.append(ready)
    t_ready = time.monotonic()
    for r in readies:
        r.wait(max(1.0, 120 - (time.monotonic() - t_ready)))
    time.sleep(1.0 if loads else 0.0)
    m.fresh_watch()  # a stream of its own per case: no backlog of the case before
    t0, ev0, co0 = time.monotonic(), m.watch.events, m.watch.connects
    res = m.case(n, ways, CASE_BUDGET_S)
    took = time.monotonic() - t0
    print(f"    {name}: the dedicated stream reader: {m.watch.events - ev0} events, "
          f"{m.watch.connects - co0} re-connects during the case", flush=True)
    stop.set()
    notes = {}
    for p in procs:
        p.join(max(5.0, seconds - (time.monotonic() - t_ready) + 30))
        if p.is_alive():
            p.kill()
            notes[p.name.removeprefix("load-")] = "killed: did not stop"
    while True:
        try:
            k, v = out.get(timeout=1.0)
            notes[k] = v
        except queue.Empty:
            break
    for ld in loads:
        print(f"    {name}: load {ld}: {notes.get(ld, 'no report')}", flush=True)
    return {"name": name, "res": res, "took": took, "notes": notes}


def fmt(x: float) -> str:
    return "-" if x != x else f"{x:.1f}"


def table(rows: list[dict], ways: list[str]) -> list[str]:
    out = [f"{'case':<10} {'way':<5} {'ok':>4} {'failed':<22} {'p50':>7} {'p99':>7} {'max':>7}   "
           f"{'cut p50':>7} {'cut p99':>7} {'no cut':>6}   target"]
    names = {"line": "line", "api": "API", "api-new": "API+"}
    for row in rows:
        for w in ways:
            r = row["res"][w]
            fails = ", ".join(f"{v} {k}" for k, v in r["fail"].items()) or "0"
            p99, cut99 = percentile(r["rtt"], 0.99), percentile(r["cut"], 0.99)
            met = (not r["fail"] and not r["no_cut"] and p99 < TARGET_P99_MS and cut99 < TARGET_P99_MS)
            worst = max(r["rtt"], default=float("nan"))
            out.append(f"{row['name']:<10} {names[w]:<5} {len(r['rtt']):>4} {fails:<22} "
                       f"{fmt(percentile(r['rtt'], 0.5)):>7} {fmt(p99):>7} {fmt(worst):>7}"
                       f"   {fmt(percentile(r['cut'], 0.5)):>7} {fmt(cut99):>7} {r['no_cut']:>6}   "
                       f"{'met' if met else 'NOT met'}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=100, help="e-stops per way per case (default 100; at most 2000)")
    ap.add_argument("--cases", default="quiet,body,sse,jobs,jog,campaign,idle,sweep,all",
                    help="comma-separated: quiet, " + ", ".join(LOADS) + ", all (default: every one)")
    ap.add_argument("--server-root", type=Path, default=REPO, help="the checkout whose server runs (default: this)")
    ap.add_argument("--server-log", type=Path, help="write the server's output there")
    ap.add_argument("--timeout", type=float, default=3.0, help="seconds an e-stop may take (default 3)")
    args = ap.parse_args()
    n = max(5, min(args.n, 2000))
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    for c in cases:
        if c not in ("quiet", "all", *LOADS):
            ap.error(f"unknown case {c!r}")
    root = args.server_root.resolve()
    rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()
    print(f"host: {os.cpu_count()} cores, load average {open('/proc/loadavg').read().split()[:3]}; "
          f"server code {root} at {rev or '?'}", flush=True)
    with tempfile.TemporaryDirectory(prefix="workcell-bench-") as tmp:
        proc, base, lines = start_server(root, tmp)
        rows = []
        try:
            health = httpx.get(base + "/api/health", timeout=10).json()
            estop_port = health.get("estop_port")
            ways = (["line"] if estop_port else []) + ["api", "api-new"]
            print(f"server at {base}, stop line {'on port ' + str(estop_port) if estop_port else 'none'}; "
                  f"RSS {rss_mb(proc.pid):.0f} MB", flush=True)
            if any(c in ("jobs", "all") for c in cases):
                print("  " + remember_jobs(base, JOBS_REMEMBERED), flush=True)
            m = Measure(base, estop_port, args.timeout)
            time.sleep(0.5)
            for c in cases:
                loads = [] if c == "quiet" else list(LOADS) if c == "all" else [c]
                print(f"  case {c} ...", flush=True)
                row = run_case(c, loads, base, m, n, ways)
                rows.append(row)
                print("\n".join("    " + x for x in table([row], ways)[1:]), f"({row['took']:.0f} s; server RSS "
                      f"{rss_mb(proc.pid):.0f} MB)", flush=True)
                time.sleep(3.0)  # what the load left behind (closing connections, cancelled jobs) settles
            m.watch.alive = False
            lag = httpx.get(base + "/api/health", timeout=30).json().get("loop_lag")
        finally:
            stop_server(proc)
    print(f"\ne-stops: {n} per way per case, each released (untimed) before the next; ms; target p99 and cut p99 "
          f"< {TARGET_P99_MS:.0f} ms; 'line' = the stop line (a new connection each), 'API' = POST /api/estop "
          "(one kept-alive connection), 'API+' = the same on a new connection each")
    print("\n".join(table(rows, ways)))
    if lag is not None:
        print(f"loop lag (GET /api/health): {json.dumps(lag)[:600]}")
    if args.server_log:
        args.server_log.write_text("".join(lines))
    errs = [x for x in lines if "Traceback" in x or "ERROR" in x]
    print(f"server output: {len(lines)} lines, {len(errs)} with ERROR or a traceback"
          + (f"; first: {errs[0].strip()[:200]}" if errs else ""))
    print(f"load average after: {open('/proc/loadavg').read().split()[:3]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
