"""The frozen cell model: a scenario compiled into geometry, error parameters and
derived constants, computed once. Units throughout the core: millimetres,
seconds, radians (displays convert to um and deg)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .polygon import moved, symmetry_order
from .scenario import RAD_PER_DEG, Scenario

MODULES = ("gripper", "sniffer")
GRIPPER, SNIFFER = 0, 1
BEAMS = ("M", "N", "P")
UM = 1e-3  # one micrometre in mm


@dataclass(frozen=True)
class CellModel:
    scenario: Scenario
    # beams, nominal (what the design drawing says)
    beam_angle_nom_rad: np.ndarray  # (3,) rad
    beam_point_nom_mm: np.ndarray  # (3, 2) mm
    beam_z_mm: float
    # fixture and parts
    holes_nom_mm: np.ndarray  # (H, 2) mm, designed hole centres
    hole_radius_mm: float  # mm, true (unknown to the strategy)
    hole_r_eff_mm: float  # mm, where the sniffer's reading flips: half its spot over the hole (+ chamfer)
    peg_radius_mm: float
    peg_chamfer_mm: float
    sniffer_radius_mm: float
    pin_radius_mm: float
    clearance_mm: float  # mm, diametral
    insert_margin_mm: float  # mm, radial error that still inserts
    bin_pick_nom_mm: np.ndarray  # (2,)
    # sensor constants
    beam_half_hyst_mm: float  # mm
    sniff_half_hyst_mm: float  # mm
    # prismatic parts (twin-physics section 8); None for a cylinder
    peg_poly_mm: np.ndarray | None = None  # (V, 2) the peg's section in its part frame
    hole_poly_mm: np.ndarray | None = None  # (V, 2) the hole's: the peg's, every edge out by c / 2
    sniff_poly_mm: np.ndarray | None = None  # (V, 2) where the sniffer flips: the hole's edges, out by its chamfer
    peg_symmetry: int = 0  # the section's rotational symmetry order (1: none)
    plate_rotation_rad: float = 0.0  # bound on the fixture plate's rotation, rad

    @property
    def polygon(self) -> bool:
        return self.peg_poly_mm is not None

    @property
    def peg_circumradius_mm(self) -> float:
        """How far a prismatic peg's section reaches from its axis (its farthest vertex), mm."""
        return float(np.max(np.linalg.norm(self.peg_poly_mm, axis=1)))

    @property
    def n_holes(self) -> int:
        return self.holes_nom_mm.shape[0]

    @property
    def fig3(self) -> bool:
        return self.scenario.sniffer.mount == "gripper"

    @property
    def sniffer_module(self) -> int:
        return GRIPPER if self.fig3 else SNIFFER

    @property
    def sniffer_dz_mm(self) -> float:
        """Sniffer tip height relative to its module's tool height, mm."""
        return self.scenario.sniffer.gripper_height_mm if self.fig3 else 0.0

    def sniffer_in_range(self, z_module):
        """Whether the sniffer reads at all (its tip at its standoff above the plate,
        within the tolerance) when its module's tool height is z_module (array or float)."""
        sn = self.scenario.sniffer
        tip = np.asarray(z_module) + self.sniffer_dz_mm
        return np.abs(tip - (self.scenario.fixture.plate_top_mm + sn.standoff_mm)) <= sn.standoff_tol_mm + 1e-9

    @property
    def crossing_nom_mm(self) -> np.ndarray:
        """Nominal N/P crossing, the cross-beam frame C's origin (mm)."""
        return self.beam_point_nom_mm[1]


def _lens_area(d: float, rho: float, big_r: float) -> float:
    """Area of a disc of radius rho centred at distance d from the centre of a
    disc of radius big_r (rho < big_r) that lies inside it, mm^2."""
    if d <= big_r - rho:
        return np.pi * rho**2
    if d >= big_r + rho:
        return 0.0
    a = rho**2 * np.arccos(np.clip((d * d + rho * rho - big_r * big_r) / (2 * d * rho), -1, 1))
    b = big_r**2 * np.arccos(np.clip((d * d + big_r * big_r - rho * rho) / (2 * d * big_r), -1, 1))
    c = 0.5 * np.sqrt(max(0.0, (-d + rho + big_r) * (d + rho - big_r) * (d - rho + big_r) * (d + rho + big_r)))
    return float(a + b - c)


@lru_cache(maxsize=256)  # 80 bisection steps in numpy scalars: ~1.6 ms, and every campaign chunk compiles the model
def half_spot_radius(big_r: float, spot_diameter: float) -> float:
    """Distance from a hole's axis at which half the sniffer's spot (a disc of
    `spot_diameter`) lies over the hole (radius big_r): where the reading flips
    (twin-physics section 3). The edge curves away from the spot, so this is a
    little inside big_r (0.2 mm spot, 3.2 mm hole: 0.52 um). Bisection, mm."""
    rho = 0.5 * spot_diameter
    lo, hi = big_r - rho, big_r + rho
    half = 0.5 * np.pi * rho**2
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _lens_area(mid, rho, big_r) > half else (lo, mid)
    return 0.5 * (lo + hi)


def compile_model(sc: Scenario) -> CellModel:
    cb = sc.crossbeam
    beams = [cb.m, cb.n, cb.p]
    hole_radius = 0.5 * sc.peg.diameter_mm + 0.5 * sc.hole.clearance_um * UM
    w = max(sc.peg.chamfer_mm, sc.hole.chamfer_mm)
    slide = min(w, sc.insertion.force_n / sc.insertion.stiffness_n_mm) if w > 0 else 0.0
    poly = sc.peg.polygon
    rot_deg = sc.fixture.rotation_deg
    rot_deg = (1.0 if poly is not None else 0.0) if rot_deg is None else rot_deg
    hole_poly = None if poly is None else moved(poly, 0.5 * sc.hole.clearance_um * UM)
    return CellModel(
        scenario=sc,
        beam_angle_nom_rad=np.array([b.angle_deg * RAD_PER_DEG for b in beams]),
        beam_point_nom_mm=np.array([b.through_mm for b in beams], dtype=float),
        beam_z_mm=cb.height_mm,
        holes_nom_mm=np.array(sc.fixture.holes_mm, dtype=float),
        hole_radius_mm=hole_radius,
        hole_r_eff_mm=half_spot_radius(hole_radius + sc.hole.chamfer_mm, sc.sniffer.spot_mm),
        peg_radius_mm=0.5 * sc.peg.diameter_mm,
        peg_chamfer_mm=sc.peg.chamfer_mm,
        sniffer_radius_mm=0.5 * sc.sniffer.tip_diameter_mm,
        pin_radius_mm=0.5 * sc.calibration.pin_diameter_mm,
        clearance_mm=sc.hole.clearance_um * UM,
        insert_margin_mm=0.5 * sc.hole.clearance_um * UM + slide,
        bin_pick_nom_mm=np.array(sc.bin.pick_mm, dtype=float),
        beam_half_hyst_mm=0.5 * cb.hysteresis_um * UM,
        sniff_half_hyst_mm=0.5 * sc.sniffer.hysteresis_um * UM,
        peg_poly_mm=poly,
        hole_poly_mm=hole_poly,
        sniff_poly_mm=None if poly is None else moved(hole_poly, sc.hole.chamfer_mm),
        peg_symmetry=0 if poly is None else symmetry_order(poly),
        plate_rotation_rad=rot_deg * RAD_PER_DEG,
    )
