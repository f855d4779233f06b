"""A small Monte Carlo campaign on paper-1993 (the paper's Table 1), then a sweep
over the hole's clearance.

`twin.campaign.run_campaign` runs every `[[rows]]` line of the scenario with
`trials` independent cells each (each draws its own hidden truth, calibrates,
localizes its sniffer and runs one insertion cycle) and returns the dictionary
`workcell run --json` prints. The sweep builds one scenario per clearance with
`twin.scenario.apply_overrides` (the same dotted paths as `--set`) and
`twin.scenario.validate`, and runs it with `twin.campaign.trial_batch`, which
returns per-trial arrays. The same seed gives the same numbers.

Run it from anywhere (it writes nothing; about a second):

    .venv/bin/python examples/02_campaign.py
    .venv/bin/python examples/02_campaign.py --trials 2000 --seed 7
"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import numpy as np

from twin import scenario
from twin.campaign import run_campaign, trial_batch, wilson

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper-1993.toml"
CLEARANCES_UM = (10.0, 15.0, 20.0, 25.0, 30.0, 40.0)


def pct(x: float) -> str:
    return f"{100 * x:5.1f}%"


def interval(lo: float, hi: float) -> str:
    return f"{100 * lo:.1f}-{100 * hi:.1f}%"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=300, help="trials per row and per sweep point (default 300)")
    p.add_argument("--seed", type=int, default=1993, help="the campaign's seed (default 1993)")
    args = p.parse_args()

    # ---- the scenario's own table, as `workcell run paper-1993 --trials N --seed S` ----------------------
    sc = scenario.load(SCENARIO)
    result = run_campaign(sc, trials=args.trials, seed=args.seed)
    print(f"campaign {result['scenario']}: {args.trials} trials per row, seed {result['seed']}\n")
    print(f"{'row':24}{'inserted':>10}{'success':>9}{'95% interval':>15}{'paper':>9}   "
          f"insertion error mean/p95   cycle")
    for row in result["rows"]:
        lo, hi = row["success_rate_ci95"]
        paper = row["paper"]
        paper_text = f"{paper['successful']}/{paper['attempted']}" if paper else "-"
        err = row["error_um"]["insertion"] or {"mean": float("nan"), "p95": float("nan")}
        print(f"{row['label']:24}{row['successful']:>5}/{row['attempted']:<4}{pct(row['success_rate']):>9}  "
              f"{interval(lo, hi):>13}  {paper_text:>7}   "
              f"{err['mean']:5.2f}/{err['p95']:5.2f} um            {row['cycle_s']['total']:.1f} s")
    print("\nfailed trials by reason:")
    for row in result["rows"]:
        missed = row["attempted"] - row["successful"]
        declined = ", ".join(f"{why}: {n}" for why, n in row["failures"].items())
        refused = ", ".join(f"{why}: {n}" for why, n in row["refused"].items())
        missed_hole = missed - row["sensing_failed"] - sum(row["refused"].values())
        parts = ([f"missed the hole: {missed_hole}"] if missed_hole else []) \
            + ([f"declined ({declined})"] if declined else []) + ([f"refused ({refused})"] if refused else [])
        print(f"  {row['label']:24}{missed} failed" + (": " + "; ".join(parts) if parts else ""))

    # ---- a sweep over the clearance: one scenario per value, validated like a --set ---------------------
    raw = tomllib.loads(SCENARIO.read_text(encoding="utf-8"))
    print(f"\nclearance sweep (no chamfer, {args.trials} trials each, seed {args.seed}):")
    print(f"{'clearance':>10}{'margin':>9}{'success':>10}{'95% interval':>14}   insertion error mean/p95")
    for c in CLEARANCES_UM:
        data = scenario.apply_overrides(raw, {"rows": [], "hole.clearance_um": c})
        point = scenario.validate(data, source=f"sweep clearance {c:g} um")
        out = trial_batch(point, np.random.default_rng([args.seed, int(c * 1000)]), n=args.trials)
        k = int(out["inserted"].sum())
        lo, hi = wilson(k, args.trials)
        miss_um = out["insertion"][np.isfinite(out["insertion"])] * 1e3
        print(f"{c:>7g} um{c / 2:>6g} um{pct(k / args.trials):>10}{interval(lo, hi):>14}   "
              f"{miss_um.mean():5.2f}/{np.percentile(miss_um, 95):5.2f} um")


if __name__ == "__main__":
    main()
