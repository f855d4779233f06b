"""Full-pipeline campaign throughput on one core.

A trial is one insertion cycle on a calibrated cell whose sniffer is already
localized (reused): hole sniffed (spiral + Fig. 6 pattern), peg picked and
localized in passing through the cross-beam, dead-reckoning insertion, outcome.
Cells are calibrated and their sniffer localized once per `trials_per_cell`
trials, as in the paper's runs of 100 on one cell; the setup rate (a fresh cell
per trial) is printed too. Then, in the same run, the campaign with one worker
process and with two (`workcell run --workers`, see campaign_workers.py): their
rates, their ratio, and whether the two results are byte-identical.

    python benchmarks/campaign_throughput.py [--trials 1000 100000] [--per-cell 100] [--workers-trials 160000]

Prints trials/s for each size, wall-clock and per CPU second of this process
(one core's speed: on a shared host the wall clock also counts the time the
host gave the core to someone else), with numpy pinned to one thread
(OMP/OPENBLAS/MKL_NUM_THREADS=1 set before import), after a small batch of each
case has loaded the kernels (steady state). Before the cases and after them it
prints a host reference, numpy's normal draw in ns (`host_reference`): it does
not change with the twin's code, so runs on different days can be told apart
by the host's speed as well as the code's.
Exits non-zero if the worker counts' results differ.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from campaign_workers import WORKERS_TRIALS, report_workers  # noqa: E402

from twin.campaign import CHUNK, trial_batch  # noqa: E402
from twin.scenario import load, row_scenario  # noqa: E402

#: the scale issue's targets, one core (the last size measured is compared)
TARGET_CALIBRATED, TARGET_FRESH = 50_000, 20_000


def measure(sc, n: int, seed: int) -> tuple[float, float, float]:
    """(trials per wall-clock second, trials per CPU second of this process, success
    rate) for n trials in CHUNK-sized batches."""
    done, ok = 0, 0
    t0, c0 = time.perf_counter(), time.process_time()
    chunk = 0
    while done < n:
        m = min(CHUNK, n - done)
        out = trial_batch(sc, np.random.default_rng([seed, chunk]), m)
        ok += int(out["inserted"].sum())
        done += m
        chunk += 1
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    return n / dt, n / dc, ok / n


def host_reference(draws: int = 1 << 20, repeat: int = 5) -> float:
    """ns per draw of numpy's standard normal into a kept array, best of `repeat`, on
    this process's core: a workload that does not change with the twin's code (a
    campaign's own draws are ~15% of its time), to tell the host's speed at the time
    from the code's when runs on different days are compared."""
    out = np.empty(draws)
    rng = np.random.default_rng(0)
    best = np.inf
    for _ in range(repeat):
        t = time.process_time()
        rng.standard_normal(out=out)
        best = min(best, time.process_time() - t)
    return best / draws * 1e9


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, nargs="+", default=[1000, 100_000])
    ap.add_argument("--per-cell", type=int, default=100)
    ap.add_argument("--scenario", default=str(Path(__file__).resolve().parents[1] / "scenarios/paper-1993.toml"))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers-trials", type=int, default=WORKERS_TRIALS,
                    help=f"trials of the 1- and 2-worker runs (default {WORKERS_TRIALS}; 0 skips them)")
    args = ap.parse_args()
    if args.workers_trials != 0 and not 16_000 <= args.workers_trials <= 1_000_000:
        ap.error("--workers-trials: 16000 to 1000000 (two chunks per worker at least), or 0 to skip")
    base = load(args.scenario)
    sc = row_scenario(base, base.rows[0]) if base.rows else base
    print(f"scenario {sc.scenario.name} row '{base.rows[0].label if base.rows else '-'}', "
          f"numpy {np.__version__}, one thread")
    print(f"host reference at the start: numpy's normal draw {host_reference():.2f} ns (best of 5, CPU time)")
    cases = ((args.per_cell, f"cycle, {args.per_cell} trials per calibrated cell", TARGET_CALIBRATED),
             (1, "cycle + setup, a fresh cell (calibration, sniffer pass) per trial", TARGET_FRESH))
    for per_cell, what, target in cases:
        s = sc.model_copy(deep=True)
        s.campaign.trials_per_cell = per_cell
        # the kernels loaded from numba's cache before the clock starts:
        # a cold process's first chunk spends ~0.3 s on that, which is not throughput
        trial_batch(s, np.random.default_rng(0), 2 * per_cell)
        for n in args.trials:
            rate, cpu, succ = measure(s, n, args.seed)
            print(f"{what:<62} {n:>7} trials: {rate:>9.0f} trials/s wall-clock, {cpu:>7.0f} per CPU second "
                  f"(success {succ:.4f})")
        verdict = {True: "met", False: "NOT met"}
        print(f"{'':<62} target >= {target:,} trials/s on one core (the scale issue): "
              f"wall-clock {verdict[rate >= target]}, per CPU second {verdict[cpu >= target]}")
    print(f"host reference at the end:   numpy's normal draw {host_reference():.2f} ns")
    if args.workers_trials == 0:
        return 0
    print("every core, in the same run:")
    return 0 if report_workers(args.workers_trials, 2) else 1


if __name__ == "__main__":
    raise SystemExit(main())
