"""Error budget: which modelled term dominates the insertion error.

Each term of twin-physics sections 1-3 is switched off in turn (and, apart,
left on alone), with the same seed and trials as the full model, through the
same campaign code. A term's share is how much of the full model's mean
squared insertion error disappears without it; shares need not add to one
(terms interact, e.g. an install error matters through the tool offsets).
"""

from __future__ import annotations

import numpy as np

from .campaign import trial_batch
from .scenario import PRESETS, Scenario, apply_overrides, validate

#: term -> the overrides that remove it
TERMS: dict[str, dict[str, object]] = {
    "beam edge noise": {"crossbeam.edge_noise_um": 0.0},
    "sniffer edge noise": {"sniffer.edge_noise_um": 0.0},
    "latency spread": {"crossbeam.latency_min_us": 35.0, "crossbeam.latency_max_us": 35.0},
    "hysteresis": {"crossbeam.hysteresis_um": 0.0, "sniffer.hysteresis_um": 0.0},
    "repeatability at stops": {"modules.repeatability_um": 0.0},
    "jitter in passes": {"modules.pass_jitter_um": 0.0},
    "microstep tooth error": {"modules.tooth_amplitude_um": 0.0},
    "platen field": {"platen.field_amplitude_um": 0.0},
    "platen scale and rotation": {"platen.scale_ppm": 0.0, "platen.rotation_mrad": 0.0},
    "module scale": {"modules.scale_ppm": 0.0},
    "beam install error": {"crossbeam.install_angle_deg": 0.0, "crossbeam.install_offset_mm": 0.0},
}
#: a prism's own terms (twin-physics section 8)
PRISM_TERMS: dict[str, dict[str, object]] = {
    "theta axis": {"modules.theta_scale_ppm": 0.0, "modules.theta_repeatability_mrad": 0.0},
    "plate rotation": {"fixture.rotation_deg": 0.0},
}


def _with(sc: Scenario, overrides: dict[str, object]) -> Scenario:
    return validate(apply_overrides(sc.model_dump(exclude={"rows"}), overrides), source="budget")


def _summary(out: dict[str, np.ndarray]) -> dict[str, float]:
    e = out["insertion"] * 1e3
    e = e[np.isfinite(e)]  # over the insertions attempted (a declined or refused trial has no miss)
    return {"success_rate": round(float(out["inserted"].mean()), 6),
            "rms_um": round(float(np.sqrt(np.mean(e**2))), 4),
            "p95_um": round(float(np.percentile(e, 95)), 4)}


def strategy_parts(sc: Scenario) -> dict[str, dict[str, object]]:
    """part -> the override that takes it out of a beyond-the-paper preset (the paper's
    value of each option the scenario leaves to its kind, or sets on)."""
    sg = sc.strategy
    paper = PRESETS["informed"]
    return {name: {f"strategy.{name}": paper[name]} for name in PRESETS["informed_plus"]
            if sg.opt(name) != paper[name]}


def error_budget(sc: Scenario, trials: int, seed: int) -> dict:
    """The full model, then each term removed and each term alone (all other
    terms removed), on `trials` trials with `seed`. Returns a JSON-able dict."""
    def run(s: Scenario) -> dict[str, float]:
        return _summary(trial_batch(s, np.random.default_rng(seed), trials))

    terms = TERMS | (PRISM_TERMS if sc.peg.shape == "polygon" else {})
    full = run(sc)
    # with most noise removed the fault checks would test residuals against sensors quieter than
    # their models' remaining terms: the floor and each term alone run without them
    quiet = {"strategy.fault_checks": False} if sc.strategy.opt("fault_checks") else {}
    everything_off = {k: v for ov in terms.values() for k, v in ov.items()} | quiet
    floor = run(_with(sc, everything_off))
    rows = []
    for name, ov in terms.items():
        without = run(_with(sc, ov))
        alone_ov = {k: v for other, o in terms.items() if other != name for k, v in o.items()} | quiet
        alone = run(_with(sc, alone_ov))
        share = 1.0 - without["rms_um"] ** 2 / full["rms_um"] ** 2 if full["rms_um"] > 0 else 0.0
        rows.append({"term": name, "without": without, "alone": alone, "share": round(share, 4)})
    rows.sort(key=lambda r: -r["share"])
    # what each part of a beyond-the-paper strategy buys: the full model without it
    parts = []
    for name, ov in strategy_parts(sc).items():
        without = run(_with(sc, ov))
        share = 1.0 - full["rms_um"] ** 2 / without["rms_um"] ** 2 if without["rms_um"] > 0 else 0.0
        parts.append({"part": name, "without": without, "buys": round(share, 4)})
    return {"scenario": sc.scenario.name, "seed": seed, "trials": trials, "full": full,
            "all_terms_off": floor, "terms": rows, "strategy_parts": parts}


def format_budget(b: dict) -> str:
    lines = [f"error budget, {b['scenario']}: {b['trials']} trials, seed {b['seed']}; insertion error "
             f"rms/p95 um, success rate",
             f"  full model            {b['full']['rms_um']:8.3f} {b['full']['p95_um']:8.3f}  "
             f"{b['full']['success_rate']:.4f}",
             f"  every term off        {b['all_terms_off']['rms_um']:8.3f} {b['all_terms_off']['p95_um']:8.3f}  "
             f"{b['all_terms_off']['success_rate']:.4f}",
             "",
             f"  {'term':<28}{'share':>7}   {'without: rms  p95  rate':>26}   {'alone: rms  p95':>18}"]
    for r in b["terms"]:
        w, a = r["without"], r["alone"]
        lines.append(f"  {r['term']:<28}{r['share']:7.1%}   {w['rms_um']:8.3f} {w['p95_um']:7.3f} "
                     f"{w['success_rate']:7.4f}   {a['rms_um']:9.3f} {a['p95_um']:7.3f}")
    if b.get("strategy_parts"):
        lines += ["", "  what each part of the strategy buys (the full model without it; 'buys': the share of",
                  "  the mean squared insertion error that it removes)",
                  f"  {'part':<28}{'buys':>7}   {'without: rms  p95  rate':>26}"]
        for r in b["strategy_parts"]:
            w = r["without"]
            lines.append(f"  {r['part']:<28}{r['buys']:7.1%}   {w['rms_um']:8.3f} {w['p95_um']:7.3f} "
                         f"{w['success_rate']:7.4f}")
    return "\n".join(lines) + "\n"
