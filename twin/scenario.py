"""Scenario files: TOML validated by pydantic, with `--set` overrides.

Every parameter of `twin-physics.md` is a field here, with that document's
default. Units are in the field names (mm, um, s, deg, ppm, ...). A scenario
compiles into a frozen `twin.model.CellModel`; nothing here is physics.
"""

from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

from .errors import ScenarioError
from .polygon import inradius, square, validate_vertices

Pos2 = Annotated[list[float], Field(min_length=2, max_length=2)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Pos = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Real = Annotated[float, Field(allow_inf_nan=False)]


#: the search spiral's polyline may have at most this many vertices (it sizes the search's arrays)
MAX_SPIRAL_VERTICES = 50_000
#: the most trials a campaign runs per row (a sweep per point)
MAX_TRIALS = 10_000_000
Guess = Literal["rough", "nominal"]
GUESS_HELP = ("the controller's initial guess of each {what}, in the cross-beam frame: 'rough' = the true "
              "position plus guess_error_mm; 'nominal' = the drawing's (no knowledge of the displacement)")


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    @field_validator("*", mode="before")
    @classmethod
    def _no_bools_for_numbers(cls, v: Any, info: ValidationInfo) -> Any:
        """true/false is not a number (pydantic would take true as 1 um)."""
        if isinstance(v, bool) and info.field_name in cls.model_fields:
            ann = cls.model_fields[info.field_name].annotation
            if ann is not bool and bool not in get_args(ann) and ann is not Any:
                raise ValueError("a number is needed, not true/false")
        return v


class PlatenCfg(Strict):
    size_x_mm: Pos = 800.0
    size_y_mm: Pos = 1300.0
    rotation_mrad: NonNeg = Field(1.0, description="platen grid rotation, uniform +- this")
    scale_ppm: NonNeg = Field(30.0, description="platen scale error, uniform +- this")
    field_amplitude_um: NonNeg = Field(15.0, description="smooth platen error amplitude per axis")
    field_min_wavelength_mm: Pos = 500.0
    field_terms: Annotated[int, Field(ge=0, le=8)] = 3


class ModuleCfg(Strict):
    home_mm: Pos2
    home_z_mm: NonNeg = 80.0


class ModulesCfg(Strict):
    footprint_mm: Pos = 120.0
    margin_mm: NonNeg = 5.0
    start_offset_mm: NonNeg = Field(5.0, description="unknown start offset, uniform +- per axis")
    tooth_amplitude_um: NonNeg = 2.0
    tooth_pitch_mm: Pos = 1.016
    scale_ppm: NonNeg = 2.0
    repeatability_um: NonNeg = Field(2.0, description="sigma per axis at each settled stop")
    pass_jitter_um: NonNeg = Field(1.0, description="sigma per axis at each latched reading in motion")
    z_min_mm: Real = 0.0
    z_max_mm: Pos = 100.0
    safe_z_mm: Pos = 80.0
    theta_speed_deg_s: Pos = Field(180.0, description="the gripper's theta axis (turns a held part)")
    theta_accel_deg_s2: Pos = 720.0
    theta_scale_ppm: NonNeg = Field(100.0, description="theta's true turn is the reported one times (1 + this), "
                                                       "uniform +-")
    theta_repeatability_mrad: NonNeg = Field(0.1, description="sigma of theta at each stop")
    gripper: ModuleCfg = ModuleCfg(home_mm=[400.0, 230.0])
    sniffer: ModuleCfg = ModuleCfg(home_mm=[650.0, 1050.0])


#: the slowest speed a scenario may set, mm/s (a live jog's least too, twin.jog): slower, a cycle runs
#: for years (1e-9 mm/s: 2,500 of them), which is a typing slip, not an experiment
MIN_SPEED_MM_S = 0.01
Speed = Annotated[float, Field(ge=MIN_SPEED_MM_S, allow_inf_nan=False)]


class MotionCfg(Strict):
    xy_speed_mm_s: Speed = 300.0
    xy_accel_mm_s2: Pos = 2000.0
    z_speed_mm_s: Speed = 50.0
    z_accel_mm_s2: Pos = 500.0
    settle_s: NonNeg = 0.1
    gripper_s: NonNeg = Field(0.3, description="gripper open or close")
    pass_speed_mm_s: Speed = 100.0
    peg_pass_speed_mm_s: Speed | None = Field(
        None, description="the peg's pass speed if not pass_speed_mm_s: its latency bias then no "
                          "longer cancels against the sniffer's")
    sniff_speed_mm_s: Speed = 10.0
    search_speed_mm_s: Speed = Field(10.0, description="spiral search speed (paper: not given)")

    @model_validator(mode="after")
    def _limits(self) -> MotionCfg:
        for name in ("pass_speed_mm_s", "peg_pass_speed_mm_s", "sniff_speed_mm_s", "search_speed_mm_s"):
            v = getattr(self, name)
            if v is not None and v > self.xy_speed_mm_s:
                raise ValueError(f"{name} = {v} exceeds xy_speed_mm_s = {self.xy_speed_mm_s}")
        return self


class BeamCfg(Strict):
    angle_deg: Annotated[float, Field(gt=-80, lt=80)]
    through_mm: Pos2


class CrossbeamCfg(Strict):
    height_mm: Pos = 30.0
    aperture_center_x_mm: Real = 400.0
    aperture_half_width_mm: Pos = 15.0
    head_clear_z_mm: Pos = 45.0
    keepout_y_mm: Annotated[list[float], Field(min_length=2, max_length=2)] = [610.0, 700.0]
    keepout_half_x_mm: Pos = 70.0
    m: BeamCfg = BeamCfg(angle_deg=0.0, through_mm=[400.0, 650.0])
    n: BeamCfg = BeamCfg(angle_deg=40.0, through_mm=[400.0, 662.0])
    p: BeamCfg = BeamCfg(angle_deg=-35.0, through_mm=[400.0, 662.0])
    install_angle_deg: NonNeg = Field(1.0, description="true angle off nominal, uniform +-")
    install_offset_mm: NonNeg = Field(0.5, description="true line off nominal, uniform +-")
    hysteresis_um: NonNeg = 3.0
    edge_noise_um: NonNeg = 1.5
    latency_min_us: NonNeg = 20.0
    latency_max_us: NonNeg = 50.0

    @model_validator(mode="after")
    def _check(self) -> CrossbeamCfg:
        if self.latency_max_us < self.latency_min_us:
            raise ValueError("latency_max_us must be >= latency_min_us")
        if abs(self.n.angle_deg - self.p.angle_deg) < 10:
            raise ValueError("beams n and p must differ in angle by at least 10 deg")
        if self.keepout_y_mm[1] <= self.keepout_y_mm[0]:
            raise ValueError("keepout_y_mm must be [low, high]")
        return self


class SnifferCfg(Strict):
    mount: Literal["module", "gripper"] = Field(
        "module", description="'module': own module (paper Fig. 1); 'gripper': on the gripper (Fig. 3)")
    tip_diameter_mm: Pos = 3.0
    tip_offset_mm: NonNeg = Field(1.0, description="unknown tip offset, uniform +- per axis")
    gripper_offset_mm: Pos2 = Field(
        [0.0, -40.0], description="Fig. 3: nominal tip offset from the gripper axis; along y (the pass "
                                  "direction) both tools pass the 30 mm aperture")
    gripper_height_mm: float = Field(
        10.0, ge=0.0, le=50.0, allow_inf_nan=False,
        description="Fig. 3: sniffer tip above the held peg's tip (clear of the plate when the peg is in)")
    standoff_mm: Pos = 2.0
    standoff_tol_mm: NonNeg = 1.0
    hysteresis_um: NonNeg = 4.0
    edge_noise_um: NonNeg = 2.0
    spot_mm: Pos = Field(0.2, description="spot diameter: the reading flips when half the spot is over the "
                                          "hole (must be below the hole diameter)")


class BinCfg(Strict):
    pick_mm: Pos2 = [400.0, 150.0]
    tray_top_mm: NonNeg = 10.0
    pick_tip_z_mm: NonNeg = Field(5.0, description="peg tip height when standing in the tray")
    displacement_mm: NonNeg = 10.0
    guess: Guess = Field("rough", description=GUESS_HELP.format(what="pick point"))
    guess_error_mm: NonNeg = Field(2.0, description="a rough guess is the truth plus uniform +- this per axis")
    capture_radius_mm: Pos = Field(3.0, description="the three-finger gripper captures a peg whose axis is "
                                                    "within this of its own, and centres it; farther, the "
                                                    "pick fails")
    pegs: Annotated[int, Field(ge=1, le=10000)] = 50


class FixtureCfg(Strict):
    holes_mm: Annotated[list[Pos2], Field(min_length=1, max_length=16)] = [
        [370.0, 1050.0], [400.0, 1050.0], [430.0, 1050.0]]
    plate_top_mm: Pos = 10.0
    plate_half_size_mm: Pos2 = [80.0, 40.0]
    displacement_mm: NonNeg = 10.0
    rotation_deg: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] | None = Field(
        None, description="the plate's rotation about z, uniform +- this about its holes' centre; unset: 1 deg "
                          "for polygonal parts (a plate placed by hand is not square to the platen), 0 for round "
                          "ones (the paper's cells)")
    guess: Guess = Field("rough", description=GUESS_HELP.format(what="hole"))
    guess_error_mm: NonNeg = Field(2.0, description="a rough guess is the truth plus uniform +- this per axis")


class PegCfg(Strict):
    shape: Literal["cylinder", "polygon"] = Field(
        "cylinder", description="'cylinder': a round pin of diameter_mm; 'polygon': a prism whose section is "
                                "vertices_mm (twin-physics section 8)")
    diameter_mm: Pos = Field(6.35, description="a cylinder's diameter; a polygon's default is a square of this side")
    vertices_mm: Annotated[list[Pos2], Field(min_length=3, max_length=32)] | None = Field(
        None, description="polygon: the section's vertices in the part frame (mm), convex, counter-clockwise, "
                          "around the part's axis; its shape is known to the strategy (CAD), its pose is not. "
                          "Unset: a square of side diameter_mm")
    length_mm: Pos = 25.0
    protrusion_mm: Pos = Field(15.0, description="held peg's tip below the gripper's fingertips; the "
                                                 "gripper's tool height is the held peg's tip")
    chamfer_mm: NonNeg = 0.0
    grasp_offset_mm: NonNeg = Field(0.3, description="peg axis in gripper: uniform within this radius")
    grasp_rotation_deg: Annotated[float, Field(ge=0, le=45, allow_inf_nan=False)] = Field(
        5.0, description="polygon: the grasp's rotation about the gripper axis, uniform +- this (a three-finger "
                         "gripper centres a prism but does not square it)")

    @model_validator(mode="after")
    def _shape(self) -> PegCfg:
        if self.vertices_mm is not None:
            if self.shape != "polygon":
                raise ValueError("vertices_mm is for peg.shape = 'polygon'")
            try:
                validate_vertices(self.vertices_mm)
            except ValueError as err:
                raise ValueError(f"vertices_mm: {err}") from None
        return self

    @property
    def polygon(self):
        """(V, 2) the section's vertices, mm, or None for a cylinder."""
        if self.shape != "polygon":
            return None
        return square(self.diameter_mm) if self.vertices_mm is None else validate_vertices(self.vertices_mm)


class HoleCfg(Strict):
    clearance_um: Annotated[float, Field(gt=0, le=5000, allow_inf_nan=False)] = 25.0
    depth_mm: Pos = 10.0
    chamfer_mm: NonNeg = 0.0


class InsertionCfg(Strict):
    force_n: NonNeg = 5.0
    stiffness_n_mm: Pos = 100.0
    depth_mm: Pos = Field(8.0, description="how deep the peg tip goes on success")


class CalibrationCfg(Strict):
    pin_diameter_mm: Pos = 4.0
    points_per_beam: Annotated[int, Field(ge=2, le=50)] = 4
    span_mm: Pos = Field(10.0, description="crossings spread over this length of x, centred on the cross-beam "
                                          "found by a coarse pass; cut per beam to what the aperture allows")
    tooth_points_per_beam: Annotated[int, Field(ge=4, le=50)] = Field(
        12, description="with strategy.tooth_correction: crossings per beam (at sub-pitch offsets), "
                        "at least points_per_beam")


#: what each beyond-the-paper option is when a scenario leaves it unset: the paper's
#: strategy ("informed") uses none of them, the "informed_plus" preset all of them
PRESETS: dict[str, dict[str, Any]] = {
    "informed": {"cylinder_fit": "paper", "hole_pattern": "paper", "tooth_correction": False,
                 "both_directions": False, "peg_repass": False, "fault_checks": False, "repick_limit": 0,
                 "remeasure_limit": 0},
    "informed_plus": {"cylinder_fit": "lsq", "hole_pattern": "circle", "tooth_correction": True,
                      "both_directions": True, "peg_repass": True, "fault_checks": True, "repick_limit": 4,
                      "remeasure_limit": 1},
}
PRESETS["baseline"] = PRESETS["informed"]
BY_KIND = "; unset: by strategy.kind (off for 'informed', on for 'informed_plus')"


class StrategyCfg(Strict):
    kind: Literal["informed", "informed_plus", "baseline"] = Field(
        "informed", description="'informed': the paper's strategy; 'informed_plus': the same cell and sensors "
                                "used better (beyond the paper: every option below on unless set); "
                                "'baseline': no sensing")
    pass_above_tip_mm: Pos = Field(2.0, description="beams cut the tool this far above its tip")
    pass_approach_mm: Pos = Field(30.0, description="constant-speed zone starts this far before beam M")
    spiral_pitch_mm: Annotated[float, Field(ge=0.05, allow_inf_nan=False)] = 2.0
    spiral_max_radius_mm: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 15.0
    spiral_step_mm: Annotated[float, Field(ge=0.01, le=10, allow_inf_nan=False)] = Field(
        0.5, description="spiral polyline chord length")
    edge_search_mm: Annotated[float, Field(gt=0, le=200, allow_inf_nan=False)] = Field(
        20.0, description="longest move while looking for a hole edge")
    stage_before_hole_mm: Pos = Field(200.0, description="gripper waits this far before the hole in y")
    latency_compensation: bool = False
    cylinder_fit: Literal["paper", "lsq"] | None = Field(
        None, description="'paper': equations 1-4 (y from M, x from N and P); 'lsq': least squares "
                          "over all three beams, with an uncertainty (beyond the paper)" + BY_KIND)
    hole_pattern: Literal["paper", "two_diameters", "circle"] | None = Field(
        None, description="'paper': Fig. 6 (x from the first chord); 'two_diameters': x from a "
                          "second crossing through the centre found; 'circle': Fig. 6 and more diameters, "
                          "a least-squares circle over hole_edge_points points, with its covariance "
                          "(both beyond the paper)" + BY_KIND)
    hole_edge_points: Annotated[int, Field(ge=6, le=24, multiple_of=2)] = Field(
        8, description="edge points of the 'circle' pattern: Fig. 6's four and (N - 4) / 2 more diameters")
    tooth_correction: bool | None = Field(
        None, description="estimate each module's microstepping error (periodic with the known tooth pitch) "
                          "from crossings at sub-pitch offsets (the gripper's in the beam calibration, the "
                          "sniffer's in its localization, which then crosses the beams instead of passing) "
                          "and correct every reading and target" + BY_KIND)
    both_directions: bool | None = Field(
        None, description="crossings and passes alternate direction, so hysteresis and latency cancel in "
                          "each estimate rather than only between two" + BY_KIND)
    peg_repass: bool | None = Field(
        None, description="before descent the peg passes the beams again (-y, then +y), while the sniffer "
                          "sniffs: a slip in the fingers since the first pass shows, and the passes are "
                          "averaged" + BY_KIND)
    fault_checks: bool | None = Field(
        None, description="check each fit's residual against the sensors' stated noise: a sniffer "
                          "localization that disagrees with the calibration recalibrates; a flagged "
                          "measurement is measured again, never inserted on" + BY_KIND)
    repick_limit: Annotated[int, Field(ge=0, le=8)] | None = Field(
        None, description="a pass that sees no peg (the pick missed) sends the gripper back to pick again, "
                          "up to this many times, around the guess" + BY_KIND)
    remeasure_limit: Annotated[int, Field(ge=0, le=4)] | None = Field(
        None, description="extra peg passes allowed when the predicted miss probability is above "
                          "miss_threshold" + BY_KIND)
    miss_threshold: Annotated[float, Field(gt=0, lt=1)] = Field(
        0.01, description="predicted miss probability above which the strategy measures again")
    sniffer_crossings_per_beam: Annotated[int, Field(ge=2, le=50)] = Field(
        8, description="with tooth_correction: the sniffer tip's crossings of each beam")
    false_alarm_p: Annotated[float, Field(gt=0, lt=0.5)] = Field(
        0.001, description="fault checks: each check's probability of a false alarm when the readings have "
                           "their stated noise; its threshold is that quantile of the check's chi-square (a "
                           "fit's residual on its degrees of freedom; a re-pass against the first pass on 2)")

    turn: Literal["before_pass", "after_pass", "none"] = Field(
        "before_pass", description="prismatic parts: 'before_pass' turns the peg to the hole's angle (from a "
                                   "first pass's angle) and passes again, measuring the pose it inserts with; "
                                   "'after_pass' turns it after its one pass (the grasp offset carried round "
                                   "the axis goes unmeasured); 'none' inserts at the angle the grasp gave (the "
                                   "nominal angle)")

    def opt(self, name: str) -> Any:
        """A beyond-the-paper option: as set, or as the kind's preset has it."""
        v = getattr(self, name)
        return PRESETS[self.kind][name] if v is None else v

    @property
    def informed(self) -> bool:
        return self.kind != "baseline"


class FaultsCfg(Strict):
    """Faults to inject (beyond the paper); all off by default."""

    drop_reading_p: Annotated[float, Field(ge=0.0, le=1.0)] = Field(
        0.0, description="each latched switch is lost on its way to the controller with this probability")
    beam_bump_mrad: Real = Field(0.0, description="after the calibration, beam N is knocked by this angle "
                                                  "about its true point: the calibration is stale")
    peg_slip_um: NonNeg = Field(0.0, description="after its pass, the peg slips in the gripper by this "
                                                 "much, in a random direction")


class CampaignCfg(Strict):
    trials: Annotated[int, Field(ge=1, le=MAX_TRIALS)] = 100
    seed: Annotated[int, Field(ge=0)] = 1993
    trials_per_cell: Annotated[int, Field(ge=1, le=100_000)] = Field(
        1, description="insertions on each drawn cell (calibrated and its sniffer localized once); "
                       "1 = every trial an independent cell")


class PaperFigure(Strict):
    attempted: Annotated[int, Field(ge=0)]
    successful: Annotated[int, Field(ge=0)]


class RowCfg(Strict):
    label: str
    set: dict[str, Any] = Field(default_factory=dict, description="dotted path -> value overrides")
    paper: PaperFigure | None = None


class SweepCfg(Strict):
    """A grid of parameter values for `workcell sweep` (twin.sweep): each key a
    dotted parameter path, each value "START:STOP:N" or a list of values."""

    vary: dict[str, str | list[Any]] = Field(default_factory=dict)
    trials: Annotated[int, Field(ge=1, le=MAX_TRIALS)] | None = Field(
        None, description="trials per point (default: campaign.trials)")


class ScenarioMeta(Strict):
    name: str = "unnamed"
    description: str = ""


class Scenario(Strict):
    scenario: ScenarioMeta = ScenarioMeta()
    platen: PlatenCfg = PlatenCfg()
    modules: ModulesCfg = ModulesCfg()
    motion: MotionCfg = MotionCfg()
    crossbeam: CrossbeamCfg = CrossbeamCfg()
    sniffer: SnifferCfg = SnifferCfg()
    bin: BinCfg = BinCfg()
    fixture: FixtureCfg = FixtureCfg()
    peg: PegCfg = PegCfg()
    hole: HoleCfg = HoleCfg()
    insertion: InsertionCfg = InsertionCfg()
    calibration: CalibrationCfg = CalibrationCfg()
    strategy: StrategyCfg = StrategyCfg()
    faults: FaultsCfg = FaultsCfg()
    campaign: CampaignCfg = CampaignCfg()
    rows: Annotated[list[RowCfg], Field(max_length=200)] = Field(default_factory=list)
    sweep: SweepCfg | None = None

    @model_validator(mode="after")
    def _geometry(self) -> Scenario:
        sx, sy = self.platen.size_x_mm, self.platen.size_y_mm
        for i, (x, y) in enumerate(self.fixture.holes_mm):
            if not (0 <= x <= sx and 0 <= y <= sy):
                raise ValueError(f"fixture.holes_mm[{i}] = [{x}, {y}] is off the {sx} x {sy} mm platen")
        x, y = self.bin.pick_mm
        if not (0 <= x <= sx and 0 <= y <= sy):
            raise ValueError(f"bin.pick_mm = [{x}, {y}] is off the platen")
        if not self.modules.z_min_mm < self.modules.safe_z_mm <= self.modules.z_max_mm:
            raise ValueError("modules.safe_z_mm must lie in (z_min_mm, z_max_mm]")
        if self.peg.protrusion_mm > self.peg.length_mm:
            raise ValueError("peg.protrusion_mm cannot exceed peg.length_mm")
        poly = self.peg.polygon
        width = self.peg.diameter_mm if poly is None else 2 * inradius(poly)  # the narrowest across the hole
        what = "the hole diameter (peg.diameter_mm" if poly is None else "the hole's narrowest width (the polygon's"
        if self.sniffer.spot_mm >= width:
            raise ValueError(f"sniffer.spot_mm = {self.sniffer.spot_mm} must be below {what} = {width:g} plus "
                             "the clearance)")
        if self.strategy.spiral_pitch_mm >= width:
            raise ValueError(f"strategy.spiral_pitch_mm must be below {what} = {width:g})")
        sg = self.strategy
        vertices = math.pi * sg.spiral_max_radius_mm**2 / (sg.spiral_pitch_mm * sg.spiral_step_mm)
        if vertices > MAX_SPIRAL_VERTICES:
            raise ValueError(f"the search spiral would have {vertices:.3g} vertices (more than "
                             f"{MAX_SPIRAL_VERTICES}): raise strategy.spiral_step_mm or spiral_pitch_mm, or lower "
                             "spiral_max_radius_mm")
        ap = 2 * self.crossbeam.aperture_half_width_mm
        if self.calibration.span_mm > ap:
            raise ValueError(f"calibration.span_mm = {self.calibration.span_mm} exceeds the aperture "
                             f"(2 x crossbeam.aperture_half_width_mm = {ap} mm)")
        if poly is not None:
            if self.strategy.kind == "informed_plus":
                raise ValueError("peg.shape = 'polygon' runs with strategy.kind 'informed' or 'baseline' "
                                 "(informed_plus's fits are for cylinders)")
            if self.sniffer.mount != "module":
                raise ValueError("peg.shape = 'polygon' needs sniffer.mount = 'module' (the Fig. 3 mount "
                                 "is for cylinders)")
        labels = [r.label for r in self.rows]
        if len(set(labels)) != len(labels):
            raise ValueError("rows: labels must be unique")
        return self


def _format_error(err: ValidationError, prefix: str = "", overrides: dict[str, Any] | None = None) -> str:
    """Every error as `path: what is wrong`; a path an override set says so, with
    its value (the file did not say it)."""
    lines = []
    for e in err.errors():
        path = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        if overrides and path in overrides:
            path = f"{path} (set to {overrides[path]!r})"
        lines.append(f"{prefix}{path}: {msg}")
    return "; ".join(lines)


def parse_value(text: str) -> Any:
    """Read a `--set` value as a TOML value; a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][\w\-]*", text):
            return text
        raise ScenarioError(f"cannot read {text!r} as a TOML value") from None


def apply_overrides(data: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Return a copy of raw scenario data with dotted-path overrides applied.

    Each path must name a field of the schema; an unknown one is an error that
    names it and lists the keys valid at that level."""
    out = copy.deepcopy(data)
    for path, value in overrides.items():
        parts = path.split(".")
        model: type[BaseModel] = Scenario
        node = out
        for depth, key in enumerate(parts):
            fields = model.model_fields
            if key not in fields:
                where = ".".join(parts[:depth]) or "top level"
                raise ScenarioError(
                    f"unknown parameter {path!r}: no {key!r} at {where}; valid: {', '.join(fields)}")
            if depth == len(parts) - 1:
                node[key] = value
                break
            ann = fields[key].annotation
            if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
                raise ScenarioError(f"unknown parameter {path!r}: {'.'.join(parts[:depth + 1])} is a value")
            model = ann
            if key not in node:  # start from the field's default, so its other (required) keys stay set
                default = fields[key].default
                node[key] = default.model_dump() if isinstance(default, BaseModel) else {}
            node = node[key]
            if not isinstance(node, dict):
                raise ScenarioError(f"parameter {'.'.join(parts[:depth + 1])} is not a table")
    return out


def validate(data: dict[str, Any], source: str = "scenario", overrides: dict[str, Any] | None = None) -> Scenario:
    """data as a Scenario, or a ScenarioError naming `source` and each bad path (and
    which of them `overrides` set)."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(f"{source}: {_format_error(err, overrides=overrides)}") from None


def load(path: str | Path, overrides: dict[str, Any] | None = None, source: str | None = None) -> Scenario:
    """Load and validate a scenario file, applying `--set` style overrides. Errors
    name the file as `source` (default: its path; a server passes the scenario's
    name, so that no message shows where its files are)."""
    p = Path(path)
    name = source or str(p)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"no scenario file {name!r}") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as err:
        raise ScenarioError(f"cannot read scenario file {name!r}: {getattr(err, 'strerror', None) or err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{name}: not valid TOML: {err}") from None
    return validate(apply_overrides(data, overrides or {}), source=name, overrides=overrides)


def row_scenario(base: Scenario, row: RowCfg) -> Scenario:
    """The scenario one table row runs: the base with the row's overrides."""
    data = base.model_dump(exclude={"rows"})
    return validate(apply_overrides(data, row.set), source=f"rows[{row.label}]", overrides=row.set)


def json_schema() -> str:
    return json.dumps(Scenario.model_json_schema(), indent=2)


RAD_PER_DEG = math.pi / 180.0
