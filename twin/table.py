"""The text table of `workcell run`: one line per row (Table 1's columns, the
failures, the errors and the cycle split), then the failed trials by reason."""

from __future__ import annotations

COLUMNS = ["label", "clearance_um", "chamfer", "attempted", "successful", "rate [95% CI]", "paper",
           "declined", "refused", "spirals", "sniffer_um", "hole_um", "peg_um", "insertion_um",
           "total_s", "sniffing_s", "localization_s", "transport_s", "wait_s"]
CYCLE_KEYS = ["total", "sniffing", "localization", "transport", "wait"]


def _err_cell(stats: dict | None) -> str:
    return "-" if stats is None else f"{stats['mean']:.1f}/{stats['p95']:.1f}"


def table_rows(result: dict) -> list[list[str]]:
    rows = []
    for r in result["rows"]:
        lo, hi = r["success_rate_ci95"]
        paper = r["paper"]
        rows.append([
            r["label"],
            f"{r['clearance_um']:g}",
            "yes" if r["chamfer"] else "no",
            str(r["attempted"]),
            str(r["successful"]),
            f"{100 * r['success_rate']:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]",
            f"{paper['successful']}/{paper['attempted']}" if paper else "-",
            str(r["sensing_failed"]),
            str(sum(r["refused"].values())),
            str(r["spiral_searches"]),
            *(_err_cell(r["error_um"][k]) for k in ("sniffer", "hole", "peg", "insertion")),
            *("-" if r["cycle_s"][k] is None else f"{r['cycle_s'][k]:.2f}" for k in CYCLE_KEYS),
        ])
    return rows


def failure_lines(result: dict) -> list[str]:
    """Why the failed trials failed, per row: what the strategy saw and declined,
    what was refused part way, and (the truth) how many picks missed the peg."""
    out = []
    for r in result["rows"]:
        parts = [f"{why}: {n}" for why, n in r["failures"].items()]
        parts += [f"refused, {why}: {n}" for why, n in r["refused"].items()]
        if r["picks_missed"]:
            parts.append(f"truth: {r['picks_missed']} picks missed the peg")
        if parts:
            out.append(f"  {r['label']}: " + "; ".join(parts))
    return (["failed trials, by reason:"] + out) if out else []


def fault_lines(result: dict) -> list[str]:
    """Per row with injected faults or checks that fired: the trials where a fault
    acted, how many the strategy flagged, inserted on unflagged, and false alarms."""
    out = []
    for r in result["rows"]:
        f = r.get("faults")
        if not f or not (f["injected"] or f["false_alarms"] or f.get("checks")):
            continue
        det = f"{f['detected']} ({f['detected'] / f['injected']:.1%})" if f["injected"] else "-"
        checks = ", ".join(f"{k} {v}" for k, v in (f.get("checks") or {}).items())
        out.append(f"  {r['label']}: injected {f['injected']}, detected {det}, inserted_on_fault "
                   f"{f['inserted_on_fault']}, false alarms {f['false_alarms']}" + (f" [{checks}]" if checks else ""))
    return (["faults (trials; [checks: trials each flagged or acted on]):"] + out) if out else []


def angle_lines(result: dict) -> list[str]:
    """Per prism row: its angle errors (|error| mean/p95 mrad) beside the position errors
    of the table, and how many of its passes fitted an ambiguous angle."""
    out = []
    for r in result["rows"]:
        a = r.get("angle_error_mrad")
        if not a:
            continue
        cells = ", ".join(f"{k} {_err_cell(a[k])}" for k in ("hole", "peg", "insertion"))
        out.append(f"  {r['label']}: {cells}; ambiguous fits {r['ambiguous_fits']}")
    return (["angle errors (prisms, mean/p95 mrad, modulo the shape's symmetry):"] + out) if out else []


def format_table(result: dict) -> str:
    body = table_rows(result)
    widths = [max(len(c) for c in col) for col in zip(COLUMNS, *body)]

    def line(cells: list[str]) -> str:
        out = [cells[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]
        return "  ".join(out).rstrip()

    n = result["rows"][0]["attempted"] if result["rows"] else 0
    head = [
        f"scenario {result['scenario']}, seed {result['seed']}, {n} trials per row",
        "errors: mean/p95 um; paper: successful/attempted (Table 1); declined: the strategy saw its sensing "
        "fail and did not insert; refused: stopped part way by an interlock or a failed step (both count as "
        "failures); spirals: trials whose hole guess missed the hole, so the spiral ran; cycle: mean s per "
        "insertion (paper: 13 s = 2 s sniffing + 0 s localization + 11 s pick, place and transport)",
        line(COLUMNS),
    ]
    return "\n".join(head + [line(r) for r in body] + angle_lines(result) + failure_lines(result)
                     + fault_lines(result)) + "\n"
