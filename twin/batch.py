"""Growing a batch: every trial of a cell shares that cell's hidden truth and
setup (calibration, the sniffer's localization); each trial then draws its own
fixture and bin displacement, as the paper displaced them between runs, and the
operator's rough guesses of them."""

from __future__ import annotations

import dataclasses

import numpy as np

from .guesses import draw_guesses
from .model import CellModel
from .state import CellState
from .truth import CellTruth, draw_plate_rotation, turn_plate


def repeat(obj, n: int, total: int):
    """Each batch row of `obj` repeated n times, cut to `total` rows: arrays,
    dicts and tuples of them, and dataclasses whose fields are such."""
    if isinstance(obj, np.ndarray) and obj.ndim >= 1:
        return np.repeat(obj, n, axis=0)[:total]
    if isinstance(obj, dict):
        return {k: repeat(v, n, total) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return tuple(repeat(v, n, total) for v in obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.replace(obj, **{f.name: repeat(getattr(obj, f.name), n, total)
                                           for f in dataclasses.fields(obj) if f.init})
    return obj


def trials_of_cells(model: CellModel, truth: CellTruth, state: CellState, per_cell: int, total: int,
                    rng: np.random.Generator) -> tuple[CellTruth, CellState]:
    """`total` trials, `per_cell` on each cell of the batch, each with a fresh
    rigid fixture displacement and bin pick point."""
    t = repeat(truth, per_cell, total)
    s = repeat(state, per_cell, total)
    sc = model.scenario
    u = rng.uniform
    holes = model.holes_nom_mm[None] + (u(-1, 1, (total, 2)) * sc.fixture.displacement_mm)[:, None]
    pick = model.bin_pick_nom_mm[None] + u(-1, 1, (total, 2)) * sc.bin.displacement_mm
    rot = draw_plate_rotation(model, rng, total)
    if model.plate_rotation_rad:
        holes = turn_plate(holes, rot)
    t = dataclasses.replace(t, holes=holes, bin_pick=pick, plate_rot=rot)
    s.guess_holes_c, s.guess_pick_c = draw_guesses(model, t, rng)  # the operator's guesses of the new setup
    return t, s
