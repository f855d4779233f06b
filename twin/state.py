"""The changing state of a batch of cells: the controller's view (reported
positions, sensor outputs, what is held) and the hidden parts of the truth that
change as the cell runs (settled repeatability, grasp offset, filled holes).
The static truth is `twin.truth.CellTruth`; the static model `twin.model.CellModel`."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .guesses import draw_guesses
from .model import GRIPPER, SNIFFER, CellModel
from .truth import CellTruth, true_xy

HELD_NONE, HELD_PEG, HELD_PIN = 0, 1, 2
HELD_NAMES = ("none", "peg", "pin")
TOOL_HELD, TOOL_SNIFFER = 0, 1  # the gripper's held object, the sniffer tip
TOOL_NAMES = ("gripper", "sniffer")


@dataclass
class CellState:
    r: np.ndarray  # (B, 2, 3) reported module positions [module, (x, y, z)], mm
    p_true: np.ndarray  # (B, 2, 2) true axis positions at r (without eps), mm: the oracle's cache
    eps: np.ndarray  # (B, 2, 2) settled repeatability offsets (zero in motion), mm
    clock: np.ndarray  # (B, 2) each module's simulated time, s
    blocked: np.ndarray  # (B, 2, 3) bool: tool blocks beam
    beam_noise: np.ndarray  # (B, 2, 3) noise of the level at which each tool/beam next switches, mm
    sniff: np.ndarray  # (B,) hole index under the sniffer spot, -1 surface
    sniff_noise: np.ndarray  # (B, H) noise of the level at which the spot next switches per hole, mm
    held: np.ndarray  # (B,) HELD_*: what the gripper truly holds (a pick can miss)
    gripped: np.ndarray  # (B,) HELD_*: what the controller believes it holds (its fingers closed on one)
    grasp: np.ndarray  # (B, 2) true offset of the held object's axis from the gripper axis, mm
    filled: np.ndarray  # (B, H) bool
    pegs_left: np.ndarray  # (B,) int
    guess_holes_c: np.ndarray  # (B, H, 2) the controller's initial guess of each hole, from C's origin, mm
    guess_pick_c: np.ndarray  # (B, 2) its guess of the bin's pick point, from C's origin, mm
    refused: np.ndarray  # (B,) object: why the controller stopped this trial ("" = running; campaigns only)
    running: np.ndarray  # (B,) bool: refused == "", kept beside it by `refuse` (asked at every move)
    theta: np.ndarray  # (B, 2) the gripper's theta axis [reported, true], rad (prismatic parts turn with it)
    grasp_rot: np.ndarray  # (B,) true rotation of the held part in the fingers, rad
    estimates: dict = field(default_factory=dict)  # controller beliefs: name -> result
    hidden: dict = field(default_factory=dict)  # oracle-only bookkeeping (e.g. the calibration tool's offset)

    @property
    def batch(self) -> int:
        return self.r.shape[0]

    def refuse(self, mask: np.ndarray, reason: str) -> None:
        """Stop the running trials in `mask` for `reason` (the only writer of refused)."""
        new = mask & self.running
        self.refused[new] = reason
        self.running[new] = False

    def copy(self) -> CellState:
        return replace(self, **{k: v.copy() for k, v in self.__dict__.items() if isinstance(v, np.ndarray)},
                       estimates=dict(self.estimates), hidden=dict(self.hidden))


def level_sigmas(model: CellModel) -> tuple[float, float]:
    """(beam, sniffer) switching-level noise sigma in mm: edge noise and the
    module's jitter at a latched reading, added in quadrature."""
    sc = model.scenario
    j = sc.modules.pass_jitter_um
    return (np.hypot(sc.crossbeam.edge_noise_um, j) * 1e-3, np.hypot(sc.sniffer.edge_noise_um, j) * 1e-3)


def initial_state(model: CellModel, truth: CellTruth, rng: np.random.Generator) -> CellState:
    """Both modules at home at their home height, nothing held, sensors clear."""
    sc = model.scenario
    b = truth.batch
    sb, ss = level_sigmas(model)
    holes_c, pick_c = draw_guesses(model, truth, rng)
    r = np.zeros((b, 2, 3))
    r[:, GRIPPER] = sc.modules.gripper.home_mm + [sc.modules.gripper.home_z_mm]
    r[:, SNIFFER] = sc.modules.sniffer.home_mm + [sc.modules.sniffer.home_z_mm]
    return CellState(
        r=r,
        p_true=np.stack([true_xy(truth, i, r[:, i, :2]) for i in (0, 1)], axis=1),
        eps=np.zeros((b, 2, 2)),
        clock=np.zeros((b, 2)),
        blocked=np.zeros((b, 2, 3), dtype=bool),
        beam_noise=rng.standard_normal((b, 2, 3)) * sb,
        sniff=np.full(b, -1),
        sniff_noise=rng.standard_normal((b, model.n_holes)) * ss,
        held=np.full(b, HELD_NONE),
        gripped=np.full(b, HELD_NONE),
        grasp=np.zeros((b, 2)),
        filled=np.zeros((b, model.n_holes), dtype=bool),
        pegs_left=np.full(b, sc.bin.pegs),
        guess_holes_c=holes_c,
        guess_pick_c=pick_c,
        refused=np.full(b, "", dtype=object),
        running=np.ones(b, dtype=bool),
        theta=np.zeros((b, 2)),
        grasp_rot=np.zeros(b),
    )


def part_angle(truth: CellTruth, state: CellState) -> np.ndarray:
    """(B,) the held part's true orientation on the work surface, rad: the platen
    grid's rotation (the forcer rides it), the theta axis, and the grasp's turn."""
    return truth.phi + state.theta[:, 1] + state.grasp_rot


def tool_module(model: CellModel, tool: int) -> int:
    """The module that carries a tool."""
    return GRIPPER if tool == TOOL_HELD else model.sniffer_module


def tool_offset(model: CellModel, truth: CellTruth, state: CellState, tool: int) -> np.ndarray:
    """True xy offset (B, 2) of a tool's axis from its module's axis."""
    return state.grasp if tool == TOOL_HELD else truth.sniffer_offset


def tool_tip_z(model: CellModel, state: CellState, tool: int, z_module: np.ndarray) -> np.ndarray:
    """Lowest point of a tool at module height z_module. The gripper's height is
    that of a held part's tip; empty, its fingertips are the protrusion higher."""
    if tool == TOOL_HELD:
        return z_module + np.where(state.held == HELD_NONE, model.scenario.peg.protrusion_mm, 0.0)
    return z_module + model.sniffer_dz_mm


def tool_section(model: CellModel, state: CellState, tool: int) -> tuple[np.ndarray, np.ndarray]:
    """(radius, tip chamfer width) of a tool, (B,) each, mm. The empty gripper's
    fingertips are modelled as a peg-sized cylinder whose lowest point is
    `peg.protrusion_mm` above the gripper's tool height (`tool_tip_z`): an empty
    gripper at pass height (28 mm) has its fingertips at 43 mm, above the beams."""
    b = state.batch
    if tool == TOOL_SNIFFER:
        return np.full(b, model.sniffer_radius_mm), np.zeros(b)
    rad = np.where(state.held == HELD_PIN, model.pin_radius_mm, model.peg_radius_mm)
    return rad, np.where(state.held == HELD_PEG, model.peg_chamfer_mm, 0.0)


def tool_radius_at(model: CellModel, state: CellState, tool: int, h: np.ndarray) -> np.ndarray:
    """Radius (B,) of a tool's section at height h above its tip (0 where h < 0:
    the tool does not reach that height); a 45 deg tip chamfer thins the tip."""
    rad, chamfer = tool_section(model, state, tool)
    r = np.where(h < chamfer, rad - chamfer + h, rad)
    return np.where(h >= 0, r, 0.0)


def tools_on(model: CellModel, module: int) -> list[int]:
    tools = [TOOL_HELD] if module == GRIPPER else []
    if model.sniffer_module == module:
        tools.append(TOOL_SNIFFER)
    return tools
