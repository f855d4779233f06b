"""Jobs and the cell's worker thread.

Every cell command runs in ONE worker thread, one at a time, in order: a
synchronous request (jog, calibration, ...) is refused with 409 while the cell
is busy; a job (an insertion) waits in line. Campaigns do not touch the cell:
each runs in a small pool of its own threads.

A job is queued | running | succeeded | failed | cancelled. DELETE cancels: a
queued job never starts; a running campaign stops at its next motion (within a
fraction of a second); a running cell job is stopped as an e-stop would stop
it (the motion is cut where it is), without latching the e-stop.

At most `max_queued` jobs wait or run at once (more: 429 with Retry-After);
a finished job is forgotten `ttl_s` after it ended, or when more than
`max_jobs` are kept."""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
import uuid
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from server.errors import Cancelled, CellBusy, JobFinished, TooManyJobs, problem_for
from server.hosting.bus import EventBus
from server.hosting.host import CellHost
from server.hosting.jsonable import jsonable
from twin.campaign import run_campaign
from twin.errors import Stopped, UnknownName
from twin.scenario import Scenario

log = logging.getLogger("workcell.server")
TERMINAL = frozenset({"succeeded", "failed", "cancelled"})
ESTOP_REASON = "e-stop engaged"  # (a waiting job it cancels: "... before it started")


def _iso(t: float | None) -> str | None:
    return None if t is None else datetime.fromtimestamp(t, UTC).isoformat(timespec="milliseconds")


@dataclass
class Job:
    kind: str  # "insertion" | "campaign" | "sweep"
    command: str
    params: dict[str, Any]
    caller: dict[str, Any]
    id: str = field(default_factory=lambda: uuid.uuid4().hex[:16])
    number: int = 0  # its place among the server's jobs of its kind, from 1 (set as it is added)
    seq: int = 0  # its place among all the server's jobs, from 1 (set as it is added; a listing's cursor)
    status: str = "queued"
    progress: dict[str, Any] = field(default_factory=dict)
    result: Any = None
    error: dict[str, Any] | None = None
    created_at: float = field(default_factory=time.time)
    started_at: float | None = None
    finished_at: float | None = None
    cancel: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)
    #: what only its run needs (a sweep's checked grid), let go when the job ends: a job cancelled while it
    #: waits stays in the pool's queue until a worker is free
    work: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def uses_cell(self) -> bool:
        """A command of the cell (an insertion), not a campaign or a sweep, which run without it."""
        return self.kind not in ("campaign", "sweep")

    def public(self) -> dict[str, Any]:
        return {**self.summary(), "result": self.result}

    def summary(self) -> dict[str, Any]:
        """The job without its result (what a listing shows)."""
        end = self.finished_at or time.time()
        return {"job_id": self.id, "number": self.number, "kind": self.kind, "status": self.status,
                "params": self.params, "has_result": self.result is not None,
                "progress": dict(self.progress), "error": self.error,
                "created_at": _iso(self.created_at), "started_at": _iso(self.started_at),
                "finished_at": _iso(self.finished_at),
                "elapsed_s": None if self.started_at is None else round(end - self.started_at, 4),
                "location": f"/api/jobs/{self.id}"}


class _Stop(Exception):
    pass


class JobRunner:
    def __init__(self, host: CellHost, bus: EventBus, max_jobs: int = 1000, campaign_workers: int = 2,
                 max_queued: int = 64, ttl_s: float = 3600.0, campaign_processes: int = 1):
        self.host, self.bus, self.max_jobs = host, bus, max_jobs
        self.processes = campaign_processes  # each campaign's chunks run in this many worker processes
        self.max_queued, self.ttl_s = max_queued, ttl_s
        self._jobs: OrderedDict[str, Job] = OrderedDict()
        self._lock = threading.Lock()
        self._queue: queue.Queue = queue.Queue()
        self._pending = 0  # cell items queued, not started
        self._busy: str | None = None  # what the worker is doing
        self._estop_cancelled: list[str] = []  # cell jobs the worker cancelled under an engaged e-stop
        self._numbers: dict[str, int] = {}  # jobs of each kind so far (`Job.number`)
        self._seq = 0  # jobs so far (`Job.seq`)
        self._worker = threading.Thread(target=self._work, name="workcell-cell", daemon=True)
        self._pool = ThreadPoolExecutor(max_workers=campaign_workers, thread_name_prefix="workcell-campaign")
        self._stopping = False

    # ---- lifecycle -----------------------------------------------------------
    def start(self) -> None:
        self._worker.start()

    def stop(self, timeout: float = 5.0) -> None:
        with self._lock:
            self._stopping = True
        self._cancel_waiting("the server is shutting down", cell_only=False)  # first: none starts behind
        with self._lock:
            jobs = list(self._jobs.values())
        for job in jobs:
            if job.status not in TERMINAL:
                with contextlib.suppress(JobFinished):  # it may end meanwhile
                    self.cancel(job.id, reason="the server is shutting down")
        while True:  # refuse whatever still waits for the worker
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if item[0] == "call":
                item[4].cancel()
        self._queue.put(None)
        self._worker.join(timeout)
        self._pool.shutdown(wait=False, cancel_futures=True)

    @property
    def busy(self) -> str | None:
        """What occupies the cell (a command or a job), or None when it is idle."""
        with self._lock:
            if self._busy:
                return self._busy
            return f"{self._pending} queued command(s)" if self._pending else None

    # ---- the registry ----------------------------------------------------------
    def get(self, job_id: str) -> Job:
        with self._lock:
            self._expire()
            job = self._jobs.get(job_id)
            valid = list(self._jobs)[-20:]
        if job is None:
            raise UnknownName("job", job_id, valid)
        return job

    def list(self) -> list[Job]:
        with self._lock:
            self._expire()
            return list(self._jobs.values())

    def page(self, limit: int, before: int | None = None, kind: str | None = None) -> tuple[list[Job], int | None]:
        """Up to `limit` jobs, newest first, older than the job numbered `before` (`Job.seq`)
        and of `kind` if given; and the `before` of the next page (None: no more)."""
        with self._lock:
            self._expire()
            out: list[Job] = []
            for job in reversed(self._jobs.values()):
                if (before is not None and job.seq >= before) or (kind is not None and job.kind != kind):
                    continue
                if len(out) == limit:
                    return out, out[-1].seq
                out.append(job)
            return out, None

    def _expire(self) -> None:
        """Forget finished jobs older than ttl_s (under the lock)."""
        old = time.time() - self.ttl_s
        for k in [k for k, j in self._jobs.items() if j.status in TERMINAL and (j.finished_at or 0) < old]:
            del self._jobs[k]

    def _add(self, job: Job) -> None:
        with self._lock:
            if self._stopping:
                raise CellBusy("the server is shutting down")
            self._expire()
            live = sum(1 for j in self._jobs.values() if j.status not in TERMINAL)
            if live >= self.max_queued:
                raise TooManyJobs(f"{live} jobs are queued or running, the most this server takes "
                                  f"({self.max_queued}); wait for some to end, or cancel them (DELETE /api/jobs)")
            self._numbers[job.kind] = job.number = self._numbers.get(job.kind, 0) + 1
            self._seq = job.seq = self._seq + 1
            self._jobs[job.id] = job
            while len(self._jobs) > self.max_jobs:
                old = next((k for k, j in self._jobs.items() if j.status in TERMINAL), None)
                if old is None:
                    break
                del self._jobs[old]
        self._event(job)

    def _event(self, job: Job, **extra) -> None:
        self.bus.publish({"type": "job", "t_s": self.host.cell.t_s, "job_id": job.id, "number": job.number,
                          "kind": job.kind, "status": job.status, "progress": dict(job.progress), **extra})

    def _finish(self, job: Job, status: str, result: Any = None, error: dict | None = None,
                expect: str | None = None) -> bool:
        with self._lock:
            if not self._mark(job, status, result, error, expect):
                return False
        self._announce(job)
        return True

    @staticmethod
    def _mark(job: Job, status: str, result: Any = None, error: dict | None = None,
              expect: str | None = None) -> bool:
        """End `job` (under the lock) unless it has ended, or is not `expect`."""
        if job.status in TERMINAL or (expect is not None and job.status != expect):
            return False
        job.status, job.result, job.error = status, result, error
        job.finished_at = time.time()
        job.work.clear()
        return True

    def _unstarted(self, job: Job, error: dict) -> bool:
        """Cancel `job` if it is still queued (under the lock): whether it was."""
        if not self._mark(job, "cancelled", error=error, expect="queued"):
            return False
        job.cancel.set()
        return True

    def _announce(self, job: Job) -> None:
        """Tell the bus, and the job's waiters, that it ended (outside the lock)."""
        self._event(job, **({"error": job.error} if job.error else {}))
        job.done.set()

    def _cancel_waiting(self, reason: str, cell_only: bool) -> list[str]:
        """Cancel every job still queued (cell jobs alone, if `cell_only`) in one
        step under the lock: the cell's worker, which starts a job under the same
        lock, cannot start one of them while the others are being cancelled."""
        err = problem_for(Cancelled(f"{reason} before it started"))
        with self._lock:
            gone = [j for j in self._jobs.values() if (j.uses_cell or not cell_only) and self._unstarted(j, err)]
        for job in gone:
            self._announce(job)
        return [j.id for j in gone]

    # ---- cell commands -----------------------------------------------------------
    def call(self, name: str, params: dict[str, Any], caller: dict[str, Any]) -> Future:
        """Run one cell command now; refused (CellBusy) unless the cell is idle."""
        fut: Future = Future()
        with self._lock:
            if self._stopping:
                raise CellBusy("the server is shutting down")
            if self._busy or self._pending:
                raise CellBusy(f"{name}: the cell is busy ({self._busy or 'queued work'}); "
                               "one command moves the cell at a time: wait for it, or cancel the job")
            self._pending += 1
            self._queue.put(("call", name, params, caller, fut))
        return fut

    def submit(self, kind: str, command: str, params: dict[str, Any], caller: dict[str, Any]) -> Job:
        """Queue a cell job (it runs after whatever is ahead of it)."""
        job = Job(kind, command, params, caller)
        self._add(job)
        with self._lock:
            self._pending += 1
            self._queue.put(("job", job))
        return job

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            with self._lock:
                self._pending -= 1
                self._busy = item[1] if item[0] == "call" else f"job {item[1].id} ({item[1].command})"
            done = None
            try:
                done = self._call(*item[1:]) if item[0] == "call" else self._run_cell_job(item[1])
            except Exception:
                log.exception("the cell worker caught an unexpected fault")
            finally:
                with self._lock:
                    self._busy = None
            if done is not None:  # answer only once the cell is free for the next command
                try:
                    done()
                except Exception:
                    log.exception("the cell worker could not report a result")

    def _call(self, name: str, params: dict, caller: dict, fut: Future):
        if not fut.set_running_or_notify_cancel():
            return None
        try:
            result = self.host.execute(name, params, caller)
        except BaseException as err:
            error = err
            return lambda: fut.set_exception(error)
        return lambda: fut.set_result(result)

    def _run_cell_job(self, job: Job):
        with self._lock:
            if job.status != "queued":
                return None
            if self.host.estop_engaged:  # (engaged just before `estop` cancelled the waiting jobs)
                self._unstarted(job, problem_for(Cancelled(f"{ESTOP_REASON} before it started")))
                self._estop_cancelled.append(job.id)  # `estop` lists it with the others
            else:
                job.status, job.started_at = "running", time.time()
        if job.status == "cancelled":
            return lambda: self._announce(job)
        self._event(job)
        counts = {"events": 0}

        def observe(ev: dict) -> None:
            counts["events"] += 1
            job.progress = {"events": counts["events"], "t_s": ev.get("t_s"), "last_event": ev.get("type"),
                            "phase": ev.get("category", job.progress.get("phase"))}

        try:
            result = self.host.execute(job.command, job.params, job.caller, job.id, observe, job.cancel)
        except Cancelled as err:
            error = problem_for(err)
            return lambda: self._finish(job, "cancelled", error=error)
        except Exception as err:
            error = problem_for(err)
            return lambda: self._finish(job, "failed", error=error)
        job.progress = {**job.progress, "fraction": 1.0}
        return lambda: self._finish(job, "succeeded", result=result)

    # ---- campaigns -----------------------------------------------------------------
    def submit_campaign(self, scenario: Scenario, params: dict[str, Any], caller: dict[str, Any]) -> Job:
        job = Job("campaign", "campaign", params, caller)
        job.progress = {"done_trials": 0, "total_trials": None, "fraction": 0.0}
        self._add(job)
        self._pool.submit(self._run_campaign, job, scenario)
        return job

    def submit_sweep(self, scenario: Scenario, axes: list, planned: tuple, params: dict[str, Any],
                     caller: dict[str, Any], out: Path) -> Job:
        """A sweep (twin.sweep; `planned`, its checked grid: twin.sweep.plan) as a job;
        its files go to `out`/<job id>/."""
        job = Job("sweep", "sweep", params, caller)
        job.progress = {"done_trials": 0, "total_trials": None, "fraction": 0.0}
        job.work["planned"] = planned  # (the pool's queue holds the job, not the grid: 10,000 points are ~210 MB)
        self._add(job)
        self._pool.submit(self._run_campaign, job, scenario,
                          lambda progress: self._sweep(job, scenario, axes, progress, out))
        return job

    def _sweep(self, job: Job, sc: Scenario, axes: list, progress, out: Path) -> dict:
        from twin.sweep import run_sweep, write

        p = job.params
        result = run_sweep(sc, axes, p["trials"], p["seed"], progress, should_stop=job.cancel.is_set,
                           workers=self.processes, run_here=False, planned=job.work["planned"])
        paths = write(result, out / job.id)
        return {**result, "files": {k: f"/api/sweeps/{job.id}/{v.name}" for k, v in paths.items()}}

    def _run_campaign(self, job: Job, sc: Scenario, run=None) -> None:
        with self._lock:
            if job.status != "queued":
                return
            job.status, job.started_at = "running", time.time()
        self._event(job)
        base = {"command": job.kind, "job_id": job.id, "command_id": None}
        self.bus.publish({"type": "command", "t_s": self.host.cell.t_s, **base, "params": job.params,
                          "caller": job.caller})

        def progress(done: int, total: int) -> None:
            job.progress = {"done_trials": done, "total_trials": total, "fraction": round(done / total, 6)}
            self.bus.publish({"type": "job_progress", "t_s": self.host.cell.t_s, "job_id": job.id,
                              "progress": dict(job.progress)})
            if job.cancel.is_set():
                raise _Stop

        try:
            p = job.params
            if run is not None:  # a sweep
                result = jsonable(run(progress))
            else:
                result = jsonable(run_campaign(sc, trials=p["trials"], seed=p["seed"], progress=progress,
                                               should_stop=job.cancel.is_set, workers=self.processes,
                                               run_here=False))
        except (_Stop, Stopped):
            err = problem_for(Cancelled(f"{job.kind} cancelled after {job.progress.get('done_trials')} trials"))
            self._finish(job, "cancelled", error=err)
        except Exception as exc:
            log.exception("campaign job %s failed", job.id)
            err = problem_for(exc)
            self.bus.publish({"type": "error", "t_s": self.host.cell.t_s, **base, "problem": err})
            self._finish(job, "failed", error=err)
        else:
            self.bus.publish({"type": "command_result", "t_s": self.host.cell.t_s, **base, "result": result})
            self._finish(job, "succeeded", result=result)

    # ---- cancel and e-stop -----------------------------------------------------------
    def cancel(self, job_id: str, reason: str = "cancelled by DELETE") -> Job:
        job = self.get(job_id)
        with self._lock:
            status = job.status
            if status in TERMINAL:
                raise JobFinished(f"job {job_id} has already {'been ' if status == 'cancelled' else ''}{status}")
            job.cancel.set()
        err = problem_for(Cancelled(f"{reason} before it started"))
        if self._finish(job, "cancelled", error=err, expect="queued"):
            return job
        if job.uses_cell:  # running: cut its motion where it is
            self.host.stop_current()
        return job

    def cancel_all(self, reason: str = "cancelled by DELETE /api/jobs") -> list[str]:
        """Cancel every job still queued or running; their ids. The waiting ones go
        first, all at once: cutting the running one first would free the cell for
        the next in line to start moving it."""
        out = self._cancel_waiting(reason, cell_only=False)
        for job in self.list():
            if job.status not in TERMINAL:
                with contextlib.suppress(JobFinished):  # it may end meanwhile
                    self.cancel(job.id, reason)
                    out.append(job.id)
        return out

    def estop(self) -> list[str]:
        """The e-stop cancels every cell job still waiting (all at once); the running
        one stops on its own. Their ids, with any the worker found waiting under the
        engaged e-stop and cancelled itself meanwhile."""
        gone = self._cancel_waiting(ESTOP_REASON, cell_only=True)
        with self._lock:
            early, self._estop_cancelled = self._estop_cancelled, []
        return early + gone
