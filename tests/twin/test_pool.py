"""twin.pool: chunks in this process and in spawned workers, one pool for a whole
sweep, progress, and a stop asked while this process runs a chunk of its own."""

from __future__ import annotations

import json
import multiprocessing
import time
from contextlib import contextmanager

import pytest

from twin import pool
from twin.campaign import CHUNK, run_campaign
from twin.errors import Stopped
from twin.scenario import Scenario, apply_overrides, validate
from twin.sweep import parse_axis, run_sweep


@pytest.fixture()
def pools_started(monkeypatch):
    """How many pools were started (the real twin.pool.chunk_runner, counted)."""
    real, started = pool.chunk_runner, []

    @contextmanager
    def counted(executor, workers, scheduler=None):
        started.append((executor, workers))
        with real(executor, workers, scheduler) as runner:
            yield runner
    monkeypatch.setattr(pool, "chunk_runner", counted)
    return started


def test_a_sweep_starts_one_pool_and_each_point_is_its_campaign_alone(pools_started):
    """Two points of one chunk each (16,000 trials in all: pooled) with --workers 2:
    this process and one spawned worker, one pool for the sweep; every point is
    byte for byte the campaign of its settings run alone in one process, and the
    progress counts up to the sweep's trials."""
    sc = Scenario()
    seen = []
    res = run_sweep(sc, [parse_axis("hole.clearance_um=20,30")], CHUNK, 3, progress=lambda d, t: seen.append((d, t)),
                    workers=2)
    assert pools_started == [("process", 1)]
    for p in res["points"]:
        alone = run_campaign(validate(apply_overrides(sc.model_dump(exclude={"rows", "sweep"}), p["settings"])),
                             trials=CHUNK, seed=3)["rows"][0]
        assert json.dumps({k: v for k, v in alone.items() if k != "label"}) == \
            json.dumps({k: v for k, v in p.items() if k not in ("point", "settings")})
    assert seen[-1] == (2 * CHUNK, 2 * CHUNK) and [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_a_stop_lands_inside_this_process_s_own_chunk():
    """should_stop is asked at every motion of the chunk this process runs while
    the pool works: a stop asked early ends the campaign long before its chunks
    could have run, and the pool's worker is gone when it returns."""
    asked = []

    def stop() -> bool:
        asked.append(time.monotonic())
        return len(asked) > 20

    t0 = time.monotonic()
    with pytest.raises(Stopped):
        run_campaign(Scenario(), trials=6 * CHUNK, seed=1, should_stop=stop, workers=2)
    assert len(asked) == 21 and time.monotonic() - t0 < 10.0  # (6 chunks take ~25 s in one process)
    assert not multiprocessing.active_children()


def test_one_worker_runs_everything_here():
    """workers=1 through run_chunks: no pool, the chunks in order, should_stop after each."""
    calls = []

    def fn(i, should_stop=None):
        calls.append(i)
        return i * i

    assert pool.run_chunks(fn, [(1,), (2,), (3,)], [1, 1, 1], workers=1) == [1, 4, 9]
    assert calls == [1, 2, 3]
    with pytest.raises(Stopped):
        pool.run_chunks(fn, [(1,), (2,)], [1, 1], workers=1, should_stop=lambda: True)


def test_workers_fork_from_a_lone_thread_and_from_the_fork_server_beside_other_threads():
    """A process running its main thread alone (the command line) forks its workers,
    which start at once; beside another thread (the server's), a fork would copy
    that thread's half-done state, so they fork from the fork server instead."""
    import subprocess
    import sys
    import threading

    lone = subprocess.run([sys.executable, "-c", "from twin.pool import start_method; print(start_method())"],
                          capture_output=True, text=True, check=True)
    assert lone.stdout.strip() == "fork"
    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:
        assert pool.start_method() == "forkserver"
    finally:
        release.set()
        other.join()


def _slow_square(i: int, should_stop=None) -> int:
    time.sleep(0.05)
    return i * i


def test_a_ctrl_c_as_the_pool_shuts_down_is_an_interrupt_all_the_same(monkeypatch):
    """A Ctrl-C noted after the last chunk's check (here: as the finished pool shuts
    down) still ends the call as a KeyboardInterrupt, not with its results; and
    Python's own SIGINT handler is back afterwards. (Found by review: it returned
    the results, the press lost.)"""
    import os
    import signal
    from concurrent.futures import ProcessPoolExecutor

    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    real = ProcessPoolExecutor.shutdown

    def pressed_meanwhile(self, *args, **kw):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)  # (the handler runs)
        return real(self, *args, **kw)

    monkeypatch.setattr(ProcessPoolExecutor, "shutdown", pressed_meanwhile)
    with pytest.raises(KeyboardInterrupt):
        pool.run_chunks(_slow_square, [(i,) for i in range(4)], [1] * 4, workers=2, run_here=False)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert not multiprocessing.active_children()
