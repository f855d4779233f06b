"""The frozen cell model: a scenario compiled into geometry, error parameters and
derived constants, computed once. Units throughout the core: millimetres,
seconds, radians (displays convert to um and deg)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scenario import DEG, Scenario

MODULES = ("gripper", "sniffer")
GRIPPER, SNIFFER = 0, 1
BEAMS = ("M", "N", "P")
UM = 1e-3  # one micrometre in mm


@dataclass(frozen=True)
class CellModel:
    scenario: Scenario
    # beams, nominal (what the design drawing says)
    beam_angle_nom: np.ndarray  # (3,) rad
    beam_point_nom: np.ndarray  # (3, 2) mm
    beam_z: float
    # fixture and parts
    holes_nom: np.ndarray  # (H, 2) mm, designed hole centres
    hole_radius: float  # mm, true (unknown to the strategy)
    hole_r_eff: float  # mm, radius the sniffer sees (hole + chamfer)
    peg_radius: float
    peg_chamfer: float
    sniffer_radius: float
    pin_radius: float
    clearance: float  # mm, diametral
    insert_margin: float  # mm, radial error that still inserts
    bin_pick_nom: np.ndarray  # (2,)
    # sensor constants
    beam_half_hyst: float  # mm
    sniff_half_hyst: float  # mm

    @property
    def n_holes(self) -> int:
        return self.holes_nom.shape[0]

    @property
    def fig3(self) -> bool:
        return self.scenario.sniffer.mount == "gripper"

    @property
    def sniffer_module(self) -> int:
        return GRIPPER if self.fig3 else SNIFFER

    @property
    def sniffer_dz(self) -> float:
        """Sniffer tip height relative to its module's tool height, mm."""
        return self.scenario.sniffer.gripper_height_mm if self.fig3 else 0.0

    @property
    def crossing_nom(self) -> np.ndarray:
        """Nominal N/P crossing, the cross-beam frame C's origin (mm)."""
        return self.beam_point_nom[1]


def compile_model(sc: Scenario) -> CellModel:
    cb = sc.crossbeam
    beams = [cb.m, cb.n, cb.p]
    hole_radius = 0.5 * sc.peg.diameter_mm + 0.5 * sc.hole.clearance_um * UM
    w = max(sc.peg.chamfer_mm, sc.hole.chamfer_mm)
    slide = min(w, sc.insertion.force_n / sc.insertion.stiffness_n_mm) if w > 0 else 0.0
    return CellModel(
        scenario=sc,
        beam_angle_nom=np.array([b.angle_deg * DEG for b in beams]),
        beam_point_nom=np.array([b.through_mm for b in beams], dtype=float),
        beam_z=cb.height_mm,
        holes_nom=np.array(sc.fixture.holes_mm, dtype=float),
        hole_radius=hole_radius,
        hole_r_eff=hole_radius + sc.hole.chamfer_mm,
        peg_radius=0.5 * sc.peg.diameter_mm,
        peg_chamfer=sc.peg.chamfer_mm,
        sniffer_radius=0.5 * sc.sniffer.tip_diameter_mm,
        pin_radius=0.5 * sc.calibration.pin_diameter_mm,
        clearance=sc.hole.clearance_um * UM,
        insert_margin=0.5 * sc.hole.clearance_um * UM + slide,
        bin_pick_nom=np.array(sc.bin.pick_mm, dtype=float),
        beam_half_hyst=0.5 * cb.hysteresis_um * UM,
        sniff_half_hyst=0.5 * sc.sniffer.hysteresis_um * UM,
    )
