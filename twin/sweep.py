"""Sweeps: a campaign at every point of a grid of parameter values.

    workcell sweep paper-1993 --vary hole.clearance_um=10:40:7 --vary strategy.hole_pattern=paper,two_diameters

An axis is `KEY=START:STOP:N` (N values evenly from START to STOP) or
`KEY=V1,V2,...` (the values, each read as a TOML value; a bare word is a
string); the grid is the product of the axes, the first varying slowest. A
scenario's `[sweep]` table gives the same (`vary = {"KEY" = "START:STOP:N"}`).
Every point runs the base scenario (its rows left out) with the point's
settings, through `twin.campaign.run_campaigns` (every point's chunks in one
pool or cluster, started once), with the same seed at every point (common
random numbers: a difference between two points is the parameter's, not the
draws'). Written: `sweep.json` (every point: its settings,
success rate, Wilson interval, error statistics, cycle split), `sweep.csv` and
`sweep.png` (success against the first axis with its interval band, a line per
value of the second).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .campaign import Progress, run_campaigns
from .errors import ScenarioError
from .folders import writable_folder
from .scenario import Scenario, apply_overrides, parse_value, validate

MAX_POINTS = 10_000
MAX_AXIS_VALUES = 1000
FORMS = "give KEY=START:STOP:N (N values from START to STOP) or KEY=V1,V2,..."


def parse_axis(text: str) -> tuple[str, list[Any]]:
    """`KEY=START:STOP:N` or `KEY=V1,V2,...` -> (key, values). (Its errors say `vary`:
    the command line's --vary and the API's field.)"""
    key, sep, spec = text.partition("=")
    key, spec = key.strip(), spec.strip()
    if not sep or not key or not spec:
        raise ScenarioError(f"vary {text!r}: {FORMS}")
    if spec.count(":") == 2:
        a, b, n = spec.split(":")
        try:
            lo, hi, k = float(a), float(b), int(n)
        except ValueError:
            raise ScenarioError(f"vary {text!r}: START:STOP:N needs two numbers and a count") from None
        if not 1 <= k <= MAX_AXIS_VALUES:
            raise ScenarioError(f"vary {text!r}: N must be in 1..{MAX_AXIS_VALUES}")
        values: list[Any] = [round(float(v), 12) for v in np.linspace(lo, hi, k)]
    else:
        try:
            values = [parse_value(v.strip()) for v in spec.split(",") if v.strip()]
        except ScenarioError as err:
            raise ScenarioError(f"vary {text!r}: {err}; {FORMS}") from None
        if not values or len(values) > MAX_AXIS_VALUES:
            raise ScenarioError(f"vary {text!r}: give 1..{MAX_AXIS_VALUES} values")
    return key, values


def count_points(axes: list[tuple[str, list[Any]]]) -> int:
    """How many points the grid of `axes` has, checked against MAX_POINTS before
    anything is built: counted in Python integers, which do not wrap (numpy's
    int64 product of eight axes of ~800 values wraps to a small number)."""
    keys = [k for k, _ in axes]
    if len(set(keys)) != len(keys):
        raise ScenarioError("vary: each key once")
    n = math.prod(len(v) for _, v in axes) if axes else 0
    if not 1 <= n <= MAX_POINTS:
        raise ScenarioError(f"a sweep needs 1..{MAX_POINTS} points; this grid has {n}")
    return n


def grid(axes: list[tuple[str, list[Any]]]) -> list[dict[str, Any]]:
    """Every point of the product of the axes (the first axis varies slowest)."""
    count_points(axes)
    keys = [k for k, _ in axes]
    return [dict(zip(keys, combo)) for combo in itertools.product(*[v for _, v in axes])]


def axes_of(sc: Scenario, vary: list[str]) -> list[tuple[str, list[Any]]]:
    """The command line's axes, else the scenario's `[sweep]` table."""
    if vary:
        return [parse_axis(v) for v in vary]
    if sc.sweep is None or not sc.sweep.vary:
        raise ScenarioError("nothing to sweep: give --vary KEY=START:STOP:N, or a [sweep] table in the scenario")
    return [parse_axis(f"{k}={v}") if isinstance(v, str) else (k, list(v)) for k, v in sc.sweep.vary.items()]


Plan = tuple[list[dict[str, Any]], list[Scenario]]


def plan(sc: Scenario, axes: list[tuple[str, list[Any]]]) -> Plan:
    """The grid's points and each one's scenario, every one checked before any runs
    (a ScenarioError names the first point that is not a valid scenario)."""
    points = grid(axes)
    base = sc.model_dump(exclude={"rows", "sweep"})
    return points, [validate(apply_overrides(base, p), source=f"sweep point {p}") for p in points]


def run_sweep(sc: Scenario, axes: list[tuple[str, list[Any]]], trials: int, seed: int,
              progress: Progress | None = None, should_stop: Callable[[], bool] | None = None,
              workers: int = 1, executor: str = "process", scheduler: str | None = None,
              run_here: bool = True, planned: Plan | None = None) -> dict:
    """Every point of the grid: its settings and its campaign's one row (the
    chunks of all the points in one pool: `run_campaigns`). `planned`: the
    grid's `plan`, if the caller has checked it already."""
    points, scenarios = planned or plan(sc, axes)
    results = run_campaigns(scenarios, trials, seed, progress, should_stop, workers, executor, scheduler, run_here)
    out = []
    for i, (p, res) in enumerate(zip(points, results)):
        row = res["rows"][0]
        out.append({"point": i, "settings": p, **{k: v for k, v in row.items() if k != "label"}})
    return {"scenario": sc.scenario.name, "seed": seed, "trials": trials,
            "axes": [{"key": k, "values": v} for k, v in axes], "points": out}


CSV_COLUMNS = ["success_rate", "ci95_low", "ci95_high", "successful", "attempted", "sensing_failed",
               "insertion_mean_um", "insertion_p95_um", "hole_p95_um", "peg_p95_um", "cycle_total_s",
               "cycle_sniffing_s"]


def _stat(p: dict, what: str, key: str) -> Any:
    s = (p.get("error_um") or {}).get(what)
    return None if s is None else s[key]


def prepare(out: Path) -> Path:
    """Make folder `out` for a sweep's files now, before its trials run."""
    return writable_folder(out, "the sweep's folder")


def write(result: dict, out: Path) -> dict[str, Path]:
    """sweep.json, sweep.csv and sweep.png into folder `out` (made if need be); their paths."""
    prepare(out)
    paths = {"json": out / "sweep.json", "csv": out / "sweep.csv", "png": out / "sweep.png"}
    paths["json"].write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    keys = [a["key"] for a in result["axes"]]
    with paths["csv"].open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(keys + CSV_COLUMNS)
        for p in result["points"]:
            lo, hi = p["success_rate_ci95"]
            w.writerow([p["settings"][k] for k in keys] + [
                p["success_rate"], lo, hi, p["successful"], p["attempted"], p["sensing_failed"],
                _stat(p, "insertion", "mean"), _stat(p, "insertion", "p95"), _stat(p, "hole", "p95"),
                _stat(p, "peg", "p95"), p["cycle_s"]["total"], p["cycle_s"]["sniffing"]])
    plot(result, paths["png"])
    return paths


def plot(result: dict, path: Path) -> None:
    """Success against the first axis, its 95% interval as a band; a line per value
    of the second axis (the others, if any, each their own line too)."""
    import matplotlib

    matplotlib.use("Agg")  # headless
    import matplotlib.pyplot as plt

    axes = result["axes"]
    x_key = axes[0]["key"]
    groups: dict[tuple, list[dict]] = {}
    for p in result["points"]:
        rest = tuple((a["key"], p["settings"][a["key"]]) for a in axes[1:])
        groups.setdefault(rest, []).append(p)
    fig, ax = plt.subplots(figsize=(7.5, 4.6), dpi=110)
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in axes[0]["values"])
    for rest, pts in groups.items():
        xs = [p["settings"][x_key] for p in pts] if numeric else list(range(len(pts)))
        y = np.array([p["success_rate"] for p in pts]) * 100
        lo = np.array([p["success_rate_ci95"][0] for p in pts]) * 100
        hi = np.array([p["success_rate_ci95"][1] for p in pts]) * 100
        label = ", ".join(f"{'.'.join(k.split('.')[-2:])} = {v}" for k, v in rest) or "success"
        line, = ax.plot(xs, y, marker="o", label=label)
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
    if not numeric:
        ax.set_xticks(range(len(axes[0]["values"])), [str(v) for v in axes[0]["values"]])
    ax.set_xlabel(x_key)
    ax.set_ylabel("success rate, % (band: Wilson 95% interval)")
    ax.set_title(f"{result['scenario']}: {result['trials']} trials per point, seed {result['seed']}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
