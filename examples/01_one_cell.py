"""One cell through the Python API: calibrate the beams, insert one peg, and read
every estimate beside the hidden truth.

`twin.cell.Cell` is the interactive cell: a batch of one on the same executor and
strategy code as a campaign. `calibrate()` fits the three beam lines (the only
off-line step); `insert(hole=1)` runs the paper's whole cycle (localize the
sniffer, sniff the hole, pick the peg, pass it through the beams, insert). The
report puts each estimate beside the truth the strategy never sees, with its
error in micrometres, and splits the cycle time.

Run it from anywhere (it writes nothing):

    .venv/bin/python examples/01_one_cell.py
    .venv/bin/python examples/01_one_cell.py --seed 3 --hole 0
"""

from __future__ import annotations

import argparse
from pathlib import Path

from twin.cell import Cell

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper-1993.toml"


def xy(p: dict) -> str:
    return f"{p['x_mm']:9.4f}, {p['y_mm']:9.4f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=7, help="the cell's seed: its hidden truth (default 7)")
    p.add_argument("--hole", type=int, default=1, help="the hole to insert into (default 1)")
    args = p.parse_args()

    cell = Cell.from_file(SCENARIO, seed=args.seed)
    print(f"cell: {SCENARIO.stem}, seed {args.seed}")

    cal = cell.calibrate()
    print(f"\nbeam calibration (with the {cal['module']}): fitted angle beside the true install angle")
    for name, b in cal["beams"].items():
        print(f"  beam {name}: {b['angle_deg']:+9.4f} deg (true {b['true_angle_deg']:+9.4f}), "
              f"angle error {b['angle_error_mrad']:+.3f} mrad, offset error {b['offset_error_um']:+6.2f} um, "
              f"fit residual {b['residual_rms_um']:.2f} um rms")

    report = cell.insert(hole=args.hole)
    out = report["outcome"]
    if out["inserted"]:
        verdict = "inserted"
    elif out["declined"]:
        verdict = f"declined ({out['declined']})"
    else:
        verdict = "NOT inserted"
    print(f"\nhole {report['hole']}: {verdict}: true radial miss {out['radial_error_um']:.2f} um "
          f"against a {out['margin_um']:.1f} um margin (clearance {out['clearance_um']:g} um)")

    print(f"\n{'':10}{'estimate x, y (mm)':>22}{'truth x, y (mm)':>24}   error x, y, radial (um)")
    for label, key in (("sniffer", "sniffer_estimate"), ("hole", "hole_estimate"), ("peg", "peg_estimate"),
                       ("target", "target")):
        r = report.get(key)
        if r is None:
            continue
        e = r["error_um"]
        print(f"{label:10}{xy(r['estimate']):>22}{xy(r['truth']):>24}   "
              f"{e['x']:+6.2f} {e['y']:+6.2f} {e['radial']:6.2f}")

    c = report["cycle_s"]
    print(f"\ncycle {c['total']:.2f} s: sniffing {c['sniffing']:.2f} s, localization {c['localization']:.2f} s, "
          f"transport {c['transport']:.2f} s, gripper waiting {c['wait']:.2f} s")


if __name__ == "__main__":
    main()
