"""Campaign throughput with 1 and with N worker processes, in one run
(`workcell run --workers`): the same campaign (paper-1993's first row, a fresh
cell per trial, the default) timed with `run_campaign(..., workers=1)` and then
`workers=N`; the two results must be identical, byte for byte, and the ratio of
the rates is printed (the target on a 2-core machine: >= 1.7x with 2 workers).
Numbers are wall-clock on a shared machine: compare the ratio of one run. Beside
it, what the host gives N independent processes of the same work at that moment
(each its own campaign, started and warmed before the clock starts): the ceiling
any pool could reach there.

The default size is 160,000 trials (20 chunks), so that the last chunk, which
may run alone, is a small part of the run. From the command line (and here) the
workers are forked and start at once; the kernels are loaded before either
clock starts, so the forked workers have them too (a cold command's workers
each load them from numba's cache at their first chunk, ~0.25 s).

    .venv/bin/python benchmarks/campaign_workers.py                 # 160,000 trials, 2 workers
    .venv/bin/python benchmarks/campaign_workers.py --trials 32000 --workers 4
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from twin.campaign import run_campaign  # noqa: E402
from twin.scenario import apply_overrides, load, validate  # noqa: E402

TARGET_RATIO_2 = 1.7


def paper_row():
    """paper-1993's first row as a one-row scenario, and its label."""
    base = load(REPO / "scenarios" / "paper-1993.toml")
    return validate(apply_overrides(base.model_dump(), {"rows": [base.rows[0].model_dump()]})), base.rows[0].label


def measure_workers(n: int, w: int) -> tuple[dict[int, float], bool]:
    """Trials/s of `run_campaign` with 1 and with w workers, one after the other,
    on paper-1993's first row (n trials, a fresh cell per trial), and whether the
    two results are identical, byte for byte."""
    sc, _ = paper_row()
    run_campaign(sc, trials=100, seed=1)  # (the kernels loaded before either clock starts)
    rates, dumps = {}, {}
    for workers in (1, w):
        t0 = time.perf_counter()
        result = run_campaign(sc, trials=n, seed=1993, workers=workers)
        rates[workers] = n / (time.perf_counter() - t0)
        dumps[workers] = json.dumps(result)
    return rates, dumps[1] == dumps[w]


def _alone(n: int, seed: int, ready, go, out) -> None:
    """One process of `host_parallel`: imported and warmed, it waits for the others,
    then runs its own campaign in this process."""
    sc, _ = paper_row()
    run_campaign(sc, trials=100, seed=seed)  # (the kernels loaded)
    ready.wait()
    go.wait()
    run_campaign(sc, trials=n, seed=seed)
    out.put(seed)


def host_parallel(n: int, w: int) -> float:
    """Trials/s of w independent single-process campaigns of n / w trials each, run
    at once once every process has started: what this host gives w processes of
    this work right now (a shared machine's cores are not always its own), with
    no pool, no start-up and no chunk left over. The pool's ratio is read beside it."""
    ctx = multiprocessing.get_context("spawn")
    ready, go, out = ctx.Barrier(w + 1), ctx.Barrier(w + 1), ctx.Queue()
    procs = [ctx.Process(target=_alone, args=(n // w, 1993 + i, ready, go, out)) for i in range(w)]
    for p in procs:
        p.start()
    ready.wait()
    t0 = time.perf_counter()
    go.wait()
    for _ in procs:
        out.get()
    dt = time.perf_counter() - t0
    for p in procs:
        p.join()
    return (n // w) * w / dt


def report_workers(n: int, w: int) -> bool:
    """Measure and print the rates, their ratio and the target; True if identical."""
    rates, same = measure_workers(n, w)
    host = host_parallel(n, w)
    print(f"{n} trials of paper-1993 '{paper_row()[1]}', a fresh cell per trial, {os.cpu_count()} cores")
    for workers, rate in rates.items():
        print(f"  workers {workers:>2}: {rate:>9.0f} trials/s")
    ratio = rates[w] / rates[1]
    print(f"  ratio {ratio:.2f}x with {w} workers; results identical: {same}")
    if w == 2:
        print(f"  target >= {TARGET_RATIO_2}x: {'met' if ratio >= TARGET_RATIO_2 else 'NOT met'}")
    print(f"  the host, in the same run: {w} independent processes at once, {host:.0f} trials/s, "
          f"{host / rates[1]:.2f}x one; the pool reaches {rates[w] / host:.0%} of that")
    return same


#: trials of the 1- and N-worker runs: long enough that a worker's start and the last chunk are small
WORKERS_TRIALS = 160_000


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=WORKERS_TRIALS,
                    help=f"trials (default {WORKERS_TRIALS}; 16000 to 1e6)")
    ap.add_argument("--workers", type=int, default=2, help="workers of the second run (default 2)")
    args = ap.parse_args()
    if not 16_000 <= args.trials <= 1_000_000:
        ap.error("--trials: 16000 to 1000000 (two chunks per worker at least)")
    if not 2 <= args.workers <= 64:
        ap.error("--workers: 2 to 64")
    return 0 if report_workers(args.trials, args.workers) else 1


if __name__ == "__main__":
    raise SystemExit(main())
