"""Monte Carlo campaigns: batches of independent cells, each calibrated, its
sniffer localized, then one full insertion cycle, run through the very same
executor and strategy as the interactive cell. A scenario's `[[rows]]` each
override the base scenario (Table 1's rows, or a sweep); every row's result
is one object of `workcell run --json`."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from . import oracle
from .batch import trials_of_cells
from .calibration import calibrate
from .cycle import insertion_cycle, setup
from .errors import TwinError
from .executor import Executor
from .model import GRIPPER, compile_model
from .pool import run_chunks
from .scenario import RowCfg, Scenario, row_scenario
from .state import initial_state, part_angle
from .strategy import run
from .truth import draw
from .uncertainty import world_cov

CHUNK = 8_000  # trials per batch (cache-sized arrays); fixed, so a seed means the same draws at any size
Progress = Callable[[int, int], None]


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def trial_batch(sc: Scenario, rng: np.random.Generator, n: int,
                should_stop: Callable[[], bool] | None = None) -> dict[str, np.ndarray]:
    """n independent trials of one scenario; per-trial outcomes, errors (mm), times (s).
    `should_stop` is asked at every motion: True stops the batch (`twin.errors.Stopped`)."""
    model = compile_model(sc)
    per_cell = sc.campaign.trials_per_cell
    cells = -(-n // per_cell)
    truth = draw(model, rng, cells)
    st = initial_state(model, truth, rng)
    ex = Executor(model, truth, st, rng, per_trial=True, should_stop=should_stop)
    informed = sc.strategy.informed
    if informed:  # once per cell: calibrate the beams, localize the sniffer
        run(calibrate(ex))
        setup(ex)
    if per_cell > 1 or cells != n:
        truth, st = trials_of_cells(model, truth, st, per_cell, n, rng)
        ex = Executor(model, truth, st, rng, per_trial=True, should_stop=should_stop)
    hole = np.arange(n) % model.n_holes
    res = insertion_cycle(ex, hole)
    refused = st.refused.copy()
    running = refused == ""
    declined = running & (res["reason"] != "")
    out = {"inserted": res["outcome"]["inserted"] & running,
           # the true miss of each insertion made with a peg in the fingers
           "insertion": np.where(running & ~declined & res["outcome"]["holding"], res["outcome"]["radial_error"],
                                 np.nan),
           "refused": refused, "declined": np.where(running, res["reason"], ""),
           "sensing_failed": running & declined,
           "pick_missed": running & ~st.hidden.get("caught", np.ones(n, bool))}
    # a refused trial stopped somewhere: its cycle time means nothing
    out.update({f"t_{k}": np.where(running, v, np.nan) for k, v in res["cycle_s"].items()})
    if informed:
        cal = st.estimates["calibration"]
        c_world = oracle.c_origin_world(truth, cal, *st.hidden["calibration"])
        sm = model.sniffer_module
        c_s = st.estimates["sniffer"]
        peg = res["peg"]
        hole_est = res["hole"]
        t_s = oracle.at_c(truth, sm, c_world, truth.sniffer_offset)
        t_g = oracle.at_c(truth, GRIPPER, c_world, st.grasp)
        t_h = oracle.hole_at(truth, sm, hole, truth.sniffer_offset)
        out["sniffer"] = np.hypot(c_s["x"] - t_s[:, 0], c_s["y"] - t_s[:, 1])
        out["peg"] = np.hypot(peg["x"] - t_g[:, 0], peg["y"] - t_g[:, 1])
        # a trial whose sensing failed (or that was refused) has nothing to compare
        out["sniffer"] = np.where(running & c_s["ok"], out["sniffer"], np.nan)
        out["peg"] = np.where(running & peg["ok"], out["peg"], np.nan)
        out["searched"] = running & hole_est["searched"]
        out["hole"] = np.where(running & hole_est["ok"], np.linalg.norm(hole_est["centre"] - t_h, axis=-1), np.nan)
        if "phi" in peg:  # a prism: its angle, the hole's and the insertion's, in the modules' frame (rad)
            frame = truth.phi  # both modules ride the platen grid: their frame is turned by it
            out["angle_peg"] = np.where(running & peg["ok"], peg["phi"] - (part_angle(truth, st) - frame), np.nan)
            out["angle_hole"] = np.where(running & hole_est["ok"], hole_est["phi"] - (truth.plate_rot - frame),
                                         np.nan)
            out["angle_insertion"] = np.where(np.isfinite(out["insertion"]), res["outcome"]["angle_error"], np.nan)
            out["ambiguous"] = running & peg["ambiguous"]
        if "consistent" in peg:  # least-squares passes check themselves
            out["pass_flagged"] = ~(peg["consistent"] & c_s["consistent"])
        # each estimate's predicted covariance (its own fit's), beside its observed error
        for name, est in (("sniffer", c_s), ("hole", hole_est), ("peg", peg), ("insertion", res.get("plan", {}))):
            cov = world_cov(st.estimates, name, est)
            if cov is not None:
                sig = np.sqrt(np.trace(cov, axis1=1, axis2=2))
                out[f"sigma_{name}"] = np.where(np.isfinite(out[name]), sig, np.nan)
        if "plan" in res:
            out["p_miss"] = np.where(np.isfinite(out["insertion"]), res["plan"]["p_miss"], np.nan)
        flags = dict(st.estimates.get("flags", {}))
        out.update({f"check_{k}": running & v for k, v in flags.items()})
        # flagged: a check raised, or the strategy declined to insert on what it measured; a pick that
        # truly missed (not an injected fault) was rightly flagged, or declined on
        missed = st.hidden.get("missed_picks", np.zeros(n)) > 0
        if "pick_missed" in flags:
            flags["pick_missed"] = flags["pick_missed"] & ~missed
        out["flagged"] = running & np.logical_or.reduce([declined & ~missed] + [v for v in flags.values()])
        out.update({f"action_{k}": running & v for k, v in st.estimates.get("actions", {}).items()})
        fa = sc.faults
        acted = (st.hidden.get("dropped", np.zeros(n)) > 0) if fa.drop_reading_p > 0 else np.zeros(n, bool)
        out["fault_acted"] = running & (acted | (fa.beam_bump_mrad != 0) | (fa.peg_slip_um > 0))
    return out


def _stats_um(x: np.ndarray | None) -> dict | None:
    if x is None:
        return None
    x = np.asarray(x) * 1e3
    x = x[np.isfinite(x)]
    if x.size == 0:
        return None
    return {"mean": round(float(x.mean()), 3), "p95": round(float(np.percentile(x, 95)), 3),
            "max": round(float(x.max()), 3)}


def _angles(cat: dict[str, np.ndarray]) -> dict:
    """A prism's angle errors (mrad, |error|: mean, p95, max) beside its position errors,
    and how many of its pass fits were ambiguous; nothing for a cylinder."""
    if "angle_peg" not in cat:
        return {}
    return {"angle_error_mrad": {name: _stats_um(np.abs(cat[f"angle_{name}"])) for name in
                                 ("hole", "peg", "insertion")},
            "ambiguous_fits": int(cat["ambiguous"].sum())}


def _uncertainty(cat: dict[str, np.ndarray], margin_mm: float) -> dict | None:
    """Each estimate's predicted radial sigma (rms of sqrt(trace cov) over the trials)
    beside its observed rms radial error, and their ratio; the mean predicted
    probability of a miss beside the observed miss rate (over the insertions made)."""
    out = {}
    for name in ("sniffer", "hole", "peg", "insertion"):
        sig = cat.get(f"sigma_{name}")
        if sig is None:
            continue
        ok = np.isfinite(sig) & np.isfinite(cat[name])
        if not ok.any():
            continue
        pred = float(np.sqrt(np.mean(sig[ok] ** 2))) * 1e3
        obs = float(np.sqrt(np.mean(cat[name][ok] ** 2))) * 1e3
        out[name] = {"predicted_rms_um": round(pred, 3), "observed_rms_um": round(obs, 3),
                     "ratio": round(obs / pred, 3) if pred > 0 else None}
    if "p_miss" in cat:
        ok = np.isfinite(cat["p_miss"])
        if ok.any():
            out["miss_rate"] = {"predicted": round(float(cat["p_miss"][ok].mean()), 6),
                                "observed": round(float((cat["insertion"][ok] > margin_mm).mean()), 6)}
    return out or None


def _faults(cat: dict[str, np.ndarray]) -> dict | None:
    """injected: trials where an injected fault acted; detected: of those, the ones the
    strategy flagged; inserted_on_fault: the ones it inserted in without a flag;
    false_alarms: flags in trials where nothing was wrong (no fault acted, no pick truly
    missed); checks: how many trials each check flagged, and each step the plan asked
    for (a re-measure: not an alarm)."""
    if "flagged" not in cat:
        return None
    acted, flagged = cat["fault_acted"], cat["flagged"]
    inserted = np.isfinite(cat["insertion"])
    checks = {k.removeprefix("check_"): int(v.sum()) for k, v in sorted(cat.items()) if k.startswith("check_")}
    checks |= {k.removeprefix("action_"): int(v.sum()) for k, v in sorted(cat.items()) if k.startswith("action_")}
    return {"injected": int(acted.sum()), "detected": int((acted & flagged).sum()),
            "inserted_on_fault": int((acted & ~flagged & inserted).sum()),
            "false_alarms": int((~acted & flagged).sum()), "checks": {k: v for k, v in checks.items() if v}}


def _counts(reasons: np.ndarray) -> dict[str, int]:
    """{reason: count} of the non-empty reasons, most frequent first."""
    names, counts = np.unique(reasons[reasons != ""].astype(str), return_counts=True)
    return {str(w): int(c) for c, w in sorted(zip(counts, names), key=lambda p: (-p[0], p[1]))}


def _mean(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return round(float(x.mean()), 4) if x.size else None


def _chunks(trials: int) -> list[int]:
    """The chunk sizes of a row: CHUNK trials each, the last one what is left."""
    return [min(CHUNK, trials - i) for i in range(0, trials, CHUNK)]


def _chunk(rsc: Scenario, seed: int, row_index: int, chunk_index: int, n: int,
           should_stop: Callable[[], bool] | None = None) -> dict[str, np.ndarray]:
    """One chunk of a row: its own random stream, so any worker gives the same draws."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, row_index, chunk_index]))
    return trial_batch(rsc, rng, n, should_stop)


def run_row(sc: Scenario, row: RowCfg | None, row_index: int, trials: int, seed: int,
            progress: Progress | None = None, done_before: int = 0, grand_total: int | None = None,
            should_stop: Callable[[], bool] | None = None, parts: list[dict] | None = None) -> dict:
    """One row: its chunks run here in turn (or, given `parts`, already run elsewhere)."""
    rsc = row_scenario(sc, row) if row is not None else sc
    if parts is None:
        parts, done = [], 0
        for chunk_index, n in enumerate(_chunks(trials)):
            parts.append(_chunk(rsc, seed, row_index, chunk_index, n, should_stop))
            done += n
            if progress is not None:
                progress(done_before + done, grand_total or trials)
    keys = dict.fromkeys(k for p in parts for k in p)  # a check no trial of a chunk needed is not in it
    cat = {k: np.concatenate([p[k] if k in p else np.zeros(len(p["inserted"]), bool) for p in parts]) for k in keys}
    refused = _counts(cat["refused"])
    if sum(refused.values()) == trials:
        raise TwinError(f"{rsc.scenario.name}: every trial was refused ("
                        + "; ".join(f"{why}: {c}" for why, c in refused.items()) + ")")
    k = int(cat["inserted"].sum())
    lo, hi = wilson(k, trials)
    chamfer = rsc.peg.chamfer_mm > 0 or rsc.hole.chamfer_mm > 0
    return {
        "label": row.label if row is not None else rsc.scenario.name,
        "clearance_um": rsc.hole.clearance_um,
        "chamfer": chamfer,
        "margin_um": round(compile_model(rsc).insert_margin_mm * 1e3, 4),
        "attempted": trials,
        "successful": k,
        "success_rate": round(k / trials, 6),
        "success_rate_ci95": [round(lo, 6), round(hi, 6)],
        "paper": row.paper.model_dump() if (row is not None and row.paper is not None) else None,
        # failures the strategy saw (it declined to insert), and trials an interlock or a
        # failed step refused part way: all counted as failed insertions, by reason
        "sensing_failed": int((cat["declined"] != "").sum()),
        "failures": _counts(cat["declined"]),
        "refused": refused,
        "picks_missed": int(cat["pick_missed"].sum()),
        "spiral_searches": int(cat["searched"].sum()) if "searched" in cat else 0,
        "passes_flagged": int(cat["pass_flagged"].sum()) if "pass_flagged" in cat else None,
        "error_um": {name: _stats_um(cat.get(name)) for name in ("sniffer", "hole", "peg", "insertion")},
        **_angles(cat),
        "uncertainty": _uncertainty(cat, compile_model(rsc).insert_margin_mm),
        "faults": _faults(cat),
        "cycle_s": {name: _mean(cat[f"t_{name}"]) for name in ("total", "sniffing", "localization", "transport",
                                                               "wait")},
    }


#: below this many trials in all a campaign runs in this process: starting workers costs more
POOL_MIN_TRIALS = 2 * CHUNK


def run_campaign(sc: Scenario, trials: int | None = None, seed: int | None = None,
                 progress: Progress | None = None, should_stop: Callable[[], bool] | None = None,
                 workers: int = 1, executor: str = "process", scheduler: str | None = None,
                 run_here: bool = True) -> dict:
    """The whole table: one result per row (or one row for a scenario without rows).
    `workers` > 1 runs the chunks in that many processes (twin.pool: this one and
    a process pool; with `run_here` False, `workers` pool processes and none of
    the chunks here, at any size); `executor="dask"` on a dask.distributed
    cluster (at `scheduler`, or a LocalCluster of `workers`). Each chunk has its
    own random stream, so the result is the same, byte for byte, wherever and in
    however many workers the chunks run."""
    n = trials if trials is not None else sc.campaign.trials
    s = seed if seed is not None else sc.campaign.seed
    return run_campaigns([sc], n, s, progress, should_stop, workers, executor, scheduler, run_here)[0]


def run_campaigns(scenarios: list[Scenario], trials: int, seed: int, progress: Progress | None = None,
                  should_stop: Callable[[], bool] | None = None, workers: int = 1, executor: str = "process",
                  scheduler: str | None = None, run_here: bool = True) -> list[dict]:
    """`run_campaign` of each scenario (a sweep's points), `trials` per row and the
    same seed: their chunks share one pool (or cluster), started once. Each
    result is the very one `run_campaign` gives for its scenario alone."""
    tables = [(sc, list(sc.rows) or [None]) for sc in scenarios]
    rows = [(t, i, row) for t, (_, rs) in enumerate(tables) for i, row in enumerate(rs)]
    grand = trials * len(rows)
    out: list[list[dict]] = [[] for _ in tables]
    if executor == "dask" or not run_here or (workers > 1 and grand >= POOL_MIN_TRIALS):
        jobs, sizes, where = [], [], []
        for t, i, row in rows:
            rsc = row_scenario(tables[t][0], row) if row is not None else tables[t][0]
            for c, size in enumerate(_chunks(trials)):
                jobs.append((rsc, seed, i, c, size))
                sizes.append(size)
                where.append((t, i))
        parts = run_chunks(_chunk, jobs, sizes, workers, executor, scheduler, progress, should_stop, run_here)
        for t, i, row in rows:
            mine = [p for p, w in zip(parts, where) if w == (t, i)]
            out[t].append(run_row(tables[t][0], row, i, trials, seed, parts=mine))
    else:
        for k, (t, i, row) in enumerate(rows):
            out[t].append(run_row(tables[t][0], row, i, trials, seed, progress, done_before=k * trials,
                                  grand_total=grand, should_stop=should_stop))
    return [{"scenario": sc.scenario.name, "seed": seed, "rows": out[t]} for t, (sc, _) in enumerate(tables)]
