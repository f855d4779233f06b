"""Where a campaign's chunks run when there are many: a local process pool, with
this process taking chunks too (or, `run_here=False`, only handing them out),
or a dask.distributed cluster.

A chunk is one call `fn(*job)` whose result depends on its arguments only (its
own random stream), so the results, gathered in the jobs' order, are the same
whichever process ran which chunk. `workers` counts the processes at work: on
this machine, this process and `workers - 1` started ones. On Linux a worker
is forked where this process runs no other thread (the command line: it starts
in milliseconds with numpy and the twin imported, and with every kernel this
process has already called). Beside other threads (the server), whose
half-done state a fork would copy, the workers are forked from
multiprocessing's fork server instead: a single-threaded process that imported
the twin and loaded its kernels once (`twin.pool_preload`; the server starts it
at start-up, `start_fork_server`, and a campaign started in the second or so it
takes waits for it). Meanwhile this process is at work on its own chunk
instead of waiting for them. Each worker holds one chunk at a time, topped up
between the motions of this process's own chunk (or, not running one, as soon
as a chunk ends), so at the end no worker still has a queue while another is
idle.

A stop (should_stop, Ctrl-C) or a failure sets a flag every worker's chunk
reads at each of its motions, as this process's own chunk asks should_stop:
the running chunks end within a motion, and the pool is gone when the call
returns. A worker also ends when the process that owns it dies (`_end_with`),
so even a killed server or command leaves none behind.
"""

from __future__ import annotations

import multiprocessing
import os
import select
import signal
import sys
import threading
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, as_completed, wait
from contextlib import contextmanager
from multiprocessing import forkserver
from typing import Any

from .errors import Stopped, TwinError

EXECUTORS = ("process", "dask")
#: the most processes one pool (or LocalCluster) starts
MAX_WORKERS = 256


#: a worker's stop flag (None in any other process), set by its owner: see `_in_worker`
_STOP = None


def _worker_start(stop, owner: int) -> None:
    """A worker's start. Ctrl-C (SIGINT to the terminal's whole process group) is
    for the process that owns the pool, which then stops the workers itself
    (`stop`); a worker interrupted on its own would hand back an error in place
    of a result. And the worker ends if its owner dies first (`_end_with`)."""
    global _STOP
    _STOP = stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _end_with(owner)


def _end_with(owner: int) -> None:
    """End this worker when the process `owner` that hands it chunks dies (Linux:
    a thread waits on the owner's pidfd). Its parent's death is not enough: where
    the fork server forked it, that server outlives a killed owner for as long as
    any of its children lives, and a worker blocked sending its result to a dead
    owner would never end. Elsewhere a no-op."""
    if not hasattr(os, "pidfd_open"):
        return
    try:
        pidfd = os.pidfd_open(owner)
    except OSError:  # already gone
        os._exit(1)

    def watch() -> None:
        select.select([pidfd], [], [])  # readable once the owner has exited
        os._exit(1)
    threading.Thread(target=watch, name="twin-pool-owner-watch", daemon=True).start()


def _in_worker(fn: Callable[..., Any], *job: Any) -> Any:
    """fn(*job, should_stop) in a worker: its chunk asks the owner's flag at each motion."""
    return fn(*job, _STOP.is_set)


def start_method() -> str:
    """How the pool's workers start: on Linux, "fork" where this process runs its
    main thread alone (a fork copies no other thread's half-done state; numpy's
    own BLAS pool stops itself across a fork); else "forkserver": forked from a
    single-threaded server process that has the twin imported and its kernels
    loaded (where there is none, Windows, "spawn")."""
    if threading.active_count() == 1 and sys.platform.startswith("linux"):
        return "fork"
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


#: what the fork server imports before it forks any worker
PRELOAD = ["twin.pool_preload"]


def _context(method: str):
    ctx = multiprocessing.get_context(method)
    if method == "forkserver":
        ctx.set_forkserver_preload(PRELOAD)
    return ctx


def start_fork_server() -> None:
    """Start the fork server now, in the background (it imports the twin and loads
    its kernels, about a second), so that a threaded process's first campaign
    does not wait for it. The server calls this at start-up; it returns at once."""
    _context("forkserver")
    forkserver.ensure_running()


@contextmanager
def chunk_runner(executor: str, workers: int, scheduler: str | None = None):
    """(submit(fn, *args) -> future, as_completed(futures)) of a pool of workers:
    a local process pool, or a dask.distributed cluster (the optional extra
    `pip install -e '.[distributed]'`): the one at `scheduler`, else a LocalCluster
    of `workers` processes. Either way the futures answer `.result()` and `.cancel()`."""
    if executor == "process":
        ctx = _context(start_method())
        stop = ctx.Event()
        pool = ProcessPoolExecutor(max_workers=max(1, workers), mp_context=ctx, initializer=_worker_start,
                                   initargs=(stop, os.getpid()))
        try:
            yield (lambda fn, *args: pool.submit(_in_worker, fn, *args)), as_completed
        except BaseException:  # a stop or a failure: the running chunks end at their next motion
            stop.set()
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
        return
    if executor != "dask":
        raise TwinError(f"unknown executor {executor!r}; valid: {', '.join(EXECUTORS)}")
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError:
        raise TwinError("the dask executor needs dask.distributed: pip install -e '.[distributed]'") from None
    cluster = None
    try:
        if scheduler:
            client = Client(scheduler, timeout="30s")
        else:
            cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
    except OSError as err:
        raise TwinError(f"cannot reach the dask scheduler {scheduler!r}: {err}") from None
    try:
        yield (lambda fn, *args: client.submit(fn, *args, pure=False)), dask_completed
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


#: how often a process waiting on the pool asks should_stop (and for a Ctrl-C) while the pool works, s
STOP_POLL_S = 0.05


@contextmanager
def _ctrl_c_noted(executor: str):
    """While a local pool works: in the main thread, a Ctrl-C is noted, not raised
    where it lands; yields `pressed()`. Raised inside the pool's own machinery
    (a submit, its shutdown), a KeyboardInterrupt can leave a worker without the
    word to end and the process waiting for it at exit, for good: two quick
    Ctrl-Cs did so in 6 of 10 tries. Noted, the first stops the chunks at their
    next motion and is raised as a KeyboardInterrupt once the pool has gone; one
    pressed again meanwhile changes nothing (the pool is already stopping). A
    handler of the caller's own, another thread, or a cluster: left as they are."""
    if (executor != "process" or threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield lambda: False
        return
    pressed = threading.Event()
    signal.signal(signal.SIGINT, lambda _sig, _frame: pressed.set())
    try:
        yield pressed.is_set
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def run_chunks(fn: Callable[..., Any], jobs: Sequence[tuple], sizes: Sequence[int], workers: int,
               executor: str = "process", scheduler: str | None = None,
               progress: Callable[[int, int], None] | None = None,
               should_stop: Callable[[], bool] | None = None, run_here: bool = True) -> list[Any]:
    """fn(*job) for every job, in `workers` processes (or on the dask cluster), the
    results in the jobs' order. `sizes` (trials per job) feed `progress(done, total)`.
    `should_stop` is asked after every chunk, and at every motion of a chunk this
    process runs (fn(*job, should_stop)); the first failure is raised at once,
    and every chunk not yet run is cancelled.

    With `run_here` False the `workers` are all pool processes and this one runs
    no chunk: it only hands them out and asks should_stop every STOP_POLL_S (the
    server, whose own process keeps its time, and its GIL, for the API and the
    3D view). A stop or a failure ends the workers' chunks within a motion."""
    results: list[Any] = [None] * len(jobs)
    total, done = sum(sizes), 0
    asked = should_stop or (lambda: False)

    def finished(i: int, result: Any) -> None:
        nonlocal done
        results[i] = result
        done += sizes[i]
        if progress is not None:
            progress(done, total)

    here = executor == "process" and run_here  # this process is one of the workers
    spawned = min(workers - 1, len(jobs) - 1) if here else min(workers, len(jobs))
    if spawned < 1 and here:
        for i, job in enumerate(jobs):
            finished(i, fn(*job, should_stop))
            _check(asked)
        return results
    with _ctrl_c_noted(executor) as ctrl_c:
        try:
            out = _pooled(fn, jobs, executor, scheduler, spawned, here, finished, results,
                          lambda: asked() or ctrl_c())
        except Stopped:
            if not ctrl_c():
                raise
        if ctrl_c():  # (also one pressed after the last check, as the pool shut down)
            raise KeyboardInterrupt from None
    return out


def _check(asked: Callable[[], bool]) -> None:
    if asked():
        raise Stopped("stopped on request")


def _pooled(fn, jobs, executor, scheduler, spawned, here, finished, results, asked) -> list[Any]:
    """run_chunks' pool: `spawned` workers, this process running chunks too where `here`."""
    with chunk_runner(executor, spawned, scheduler) as (submit, completed):
        flying: dict[Any, int] = {}
        try:
            if executor != "process":  # a cluster: every chunk queued there at once
                flying = {submit(fn, *job): i for i, job in enumerate(jobs)}
                for fut in completed(list(flying)):
                    finished(flying.pop(fut), fut.result())
                    _check(asked)
                return results
            todo = deque(range(len(jobs)))

            def top_up() -> None:
                """Gather the pool's finished chunks; give each idle worker the next."""
                for fut in [f for f in flying if f.done()]:
                    finished(flying.pop(fut), fut.result())
                while todo and len(flying) < spawned:
                    i = todo.popleft()
                    flying[submit(fn, *jobs[i])] = i

            def between_motions() -> bool:  # (this process's own chunk asks at every motion)
                top_up()
                return asked()

            top_up()
            while todo or flying:
                if here and todo:
                    i = todo.popleft()
                    finished(i, fn(*jobs[i], between_motions))
                else:
                    wait(list(flying), timeout=STOP_POLL_S, return_when=FIRST_COMPLETED)
                top_up()
                _check(asked)
        except BaseException:
            for fut in flying:
                fut.cancel()
            raise
    return results
