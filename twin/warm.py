"""Compile the twin's numba kernels now, or load them from numba's cache.

    python -m twin.warm

numba compiles a kernel at its first call and caches it on disk (beside its
module, in __pycache__), so only the first run on a machine (or after a kernel's
source changes) pays: 40-50 s on a 2-core machine. scripts/serve and scripts/test run this first,
so that pause falls in the install step and not in an operator's first command
or a timed test; with the cache warm it takes about a second. It runs what uses
the kernels in the shapes they are called with: the interactive cell (a batch
of one) through calibration and an insertion, and a small campaign batch of
round and square pegs.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from .campaign import trial_batch
from .cell import Cell
from .scenario import load, row_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def warm() -> float:
    """Run every kernel once; returns the seconds it took."""
    t0 = time.perf_counter()
    cell = Cell.from_file(SCENARIOS / "paper-1993.toml", seed=1)
    cell.calibrate(points_per_beam=2)
    cell.insert(1)
    for name in ("paper-1993", "square-peg"):
        base = load(SCENARIOS / f"{name}.toml")
        sc = row_scenario(base, base.rows[0]) if base.rows else base
        for per_cell in (1, 4):
            sc.campaign.trials_per_cell = per_cell
            trial_batch(sc, np.random.default_rng(0), 8)
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"twin.warm: the kernels are ready ({warm():.1f} s)", file=sys.stderr)
