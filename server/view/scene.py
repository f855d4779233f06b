"""The viewer's scene graph: every node the cell needs, added once per build
(a reset), later only moved, recoloured or shown/hidden by `server.view`.

Scene units are metres (the twin's millimetres times `M`); z is up, height
above the work surface, as in twin-physics section 1. Node names:

    /cell/platen, /cell/surface          overhead platen (outline, grid), work surface
    /cell/crossbeam/beam/{M,N,P}         true beam lines (colour: made / broken)
    /cell/crossbeam/head/...             emitter and receiver heads
    /cell/fixture/plate, /hole{i}/...    plate, true holes (a frame at each axis, children local:
                                         bore, rim, fitted circle, edge points, an inserted peg)
    /cell/{gripper,sniffer}              a module, at its true axis (x, y, 0)
    /cell/{module}/forcer                its footprint box, hanging from the platen
    /cell/{module}/tool                  its tool frame, at tool height z
    /cell/gripper/tool/{peg,pin}         the held part (offset: the true grasp)
    /cell/{module}/tool/sniffer          the sniffer tip (offset: the true tip offset)
    /cell/belief/...                     where the controller believes things are
    /cell/trail/...                      tool paths (see view.Trail)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import viser

from twin.model import BEAMS, MODULES, CellModel
from twin.truth import CellTruth

M = 1e-3  # one millimetre in scene units (metres)
PLATEN_Z_MM = 260.0  # underside of the overhead platen (the twin has no z for it; tools reach 100 mm)
FORCER_H_MM = 40.0

MADE = (40, 190, 90)
BROKEN = (235, 45, 45)
COLOR = {
    "platen": (120, 135, 160), "gripper": (60, 110, 200), "sniffer": (225, 140, 40), "head": (70, 72, 82),
    "plate": (175, 178, 188), "hole": (20, 20, 26), "rim": (60, 60, 70), "peg": (205, 210, 220),
    "pin": (235, 195, 60), "tray": (120, 95, 70), "fit": (0, 190, 255), "sigma": (230, 60, 200), "edge": (255, 220, 0),
    "belief": (120, 170, 255), "nominal": (150, 150, 255), "quill": (150, 155, 165),
}
SPOT = {"hole": (40, 200, 90), "surface": (240, 170, 30), "out_of_range": (120, 120, 120)}


def mm3(x, y, z=0.0) -> np.ndarray:
    return np.array([x, y, z], dtype=float) * M


def rectangle(x0: float, y0: float, x1: float, y1: float, z: float) -> np.ndarray:
    """(4, 2, 3) m: the sides of an axis-aligned rectangle (mm) at height z (mm), as line segments."""
    c = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z], [x0, y0, z]], dtype=float) * M
    return np.stack([c[:-1], c[1:]], axis=1)


def circle(cx: float, cy: float, r: float, z: float, n: int = 64) -> np.ndarray:
    """A circle as (n, 2, 3) line segments, mm in, metres out."""
    a = np.linspace(0, 2 * np.pi, n + 1)
    p = np.stack([cx + r * np.cos(a), cy + r * np.sin(a), np.full_like(a, z)], axis=-1) * M
    return np.stack([p[:-1], p[1:]], axis=1)


def ellipse(cx: float, cy: float, a: float, b: float, angle_rad: float, z: float, n: int = 64) -> np.ndarray:
    """An ellipse (semi-axes a, b; a's angle from x) as (n, 2, 3) line segments, mm in, metres out."""
    t = np.linspace(0, 2 * np.pi, n + 1)
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    x, y = a * np.cos(t), b * np.sin(t)
    p = np.stack([cx + c * x - s * y, cy + s * x + c * y, np.full_like(t, z)], axis=-1) * M
    return np.stack([p[:-1], p[1:]], axis=1)


def beam_ends(point, angle_rad: float, cx: float, half_x: float) -> np.ndarray:
    """The two ends (2, 2) mm of a beam line through `point`, at x = cx -+ half_x."""
    d = np.array([np.cos(angle_rad), np.sin(angle_rad)])
    s = np.array([cx - half_x - point[0], cx + half_x - point[0]]) / d[0]
    return np.asarray(point, dtype=float)[None] + s[:, None] * d[None]


def z_quat(angle_rad: float) -> tuple[float, float, float, float]:
    return (float(np.cos(angle_rad / 2)), 0.0, 0.0, float(np.sin(angle_rad / 2)))


def prism_mesh(vertices: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A convex prism (section `vertices` (V, 2) mm, counter-clockwise) from z = -h/2 to
    h/2, centred like viser's cylinder: (vertices (2V, 3) m, faces (F, 3))."""
    v = len(vertices)
    pts = np.concatenate([np.column_stack([vertices, np.full(v, -height / 2)]),
                          np.column_stack([vertices, np.full(v, height / 2)])]) * M
    sides = [[i, (i + 1) % v, v + (i + 1) % v] for i in range(v)] + [[i, v + (i + 1) % v, v + i] for i in range(v)]
    caps = [[0, k + 1, k] for k in range(1, v - 1)] + [[v, v + k, v + k + 1] for k in range(1, v - 1)]
    return pts.astype(np.float32), np.array(sides + caps, dtype=np.uint32)


def polygon_loop(vertices: np.ndarray, z: float) -> np.ndarray:
    """A closed polygon (V, 2) mm at height z mm as (V, 2, 3) line segments, metres."""
    p = np.column_stack([vertices, np.full(len(vertices), z)]) * M
    return np.stack([p, np.roll(p, -1, axis=0)], axis=1)


def add_part(scene, name: str, model: CellModel, radius_mm: float, length_mm: float, color, **kw):
    """A part true to its shape: the peg's prism where the cell's peg is one (`radius_mm`
    then unused), else a cylinder of that radius."""
    if model.polygon and radius_mm == model.peg_radius_mm:
        verts, faces = prism_mesh(model.peg_poly_mm, length_mm)
        return scene.add_mesh_simple(name, verts, faces, color=color, flat_shading=True, side="double", **kw)
    return scene.add_cylinder(name, radius=radius_mm * M, height=length_mm * M, color=color, **kw)


def hidden_segment() -> np.ndarray:
    return np.zeros((1, 2, 3), dtype=np.float32)


@dataclass
class ModuleNodes:
    frame: viser.FrameHandle
    tool: viser.FrameHandle
    ghost: viser.FrameHandle
    ghost_tool: viser.FrameHandle
    label: viser.LabelHandle | None = None
    peg: viser.CylinderHandle | viser.MeshHandle | None = None  # a prism: a mesh
    pin: viser.CylinderHandle | None = None


@dataclass
class HoleNodes:
    frame: viser.FrameHandle  # at the true hole axis, plate top: children in local coordinates
    fit: viser.LineSegmentsHandle
    edges: list[viser.IcosphereHandle]
    peg: viser.CylinderHandle | viser.MeshHandle
    sigma: viser.LineSegmentsHandle  # the fitted centre's 1-sigma ellipse, magnified (SIGMA_MAGNIFY)


@dataclass
class Nodes:
    modules: dict[str, ModuleNodes]
    beams: dict[str, viser.LineSegmentsHandle]
    belief_beams: dict[str, viser.LineSegmentsHandle]
    holes: list[HoleNodes]
    sniffer_tip: viser.FrameHandle  # the sniffer tool's frame (under its module's tool frame)
    spot: viser.CylinderHandle
    belief: viser.FrameHandle
    trail: viser.FrameHandle
    c_marks: dict[str, viser.IcosphereHandle]
    tray_peg: viser.CylinderHandle | viser.MeshHandle
    labels: dict[str, list]  # camera preset -> the labels shown with it (`show_labels`)
    extra: list = field(default_factory=list)


def show_labels(nodes: Nodes, preset: str) -> None:
    """The labels of one camera preset, the others hidden."""
    shown = {id(h) for h in nodes.labels.get(preset, nodes.labels["Overview"])}
    for group in nodes.labels.values():
        for h in group:
            h.visible = id(h) in shown


def _module(scene: viser.SceneApi, name: str, model: CellModel, r, p_true) -> ModuleNodes:
    sc = model.scenario
    fp = sc.modules.footprint_mm
    frame = scene.add_frame(f"/cell/{name}", show_axes=False, position=mm3(p_true[0], p_true[1]))
    scene.add_box(f"/cell/{name}/forcer", color=COLOR[name], dimensions=mm3(fp, fp, FORCER_H_MM),
                  position=mm3(0, 0, PLATEN_Z_MM - 1.0 - FORCER_H_MM / 2), opacity=0.85)
    # its footprint grown by half the interlock's margin, on the work surface: two such squares may
    # touch, never overlap
    half = fp / 2 + sc.modules.margin_mm / 2
    scene.add_line_segments(f"/cell/{name}/footprint", rectangle(-half, -half, half, half, 0.6), COLOR[name],
                            thickness=1.0, thickness_units="screen")
    label = scene.add_label(f"/cell/{name}/label", name, position=mm3(0, 0, PLATEN_Z_MM - FORCER_H_MM - 8))
    tool = scene.add_frame(f"/cell/{name}/tool", show_axes=False, position=mm3(0, 0, r[2]))
    quill_len = PLATEN_Z_MM - FORCER_H_MM - 35.0
    scene.add_cylinder(f"/cell/{name}/tool/quill", radius=8 * M, height=quill_len * M, color=COLOR["quill"],
                       position=mm3(0, 0, 35.0 + quill_len / 2))
    ghost = scene.add_frame(f"/cell/belief/{name}", show_axes=False, position=mm3(r[0], r[1]))
    scene.add_box(f"/cell/belief/{name}/forcer", color=COLOR["belief"], dimensions=mm3(fp, fp, FORCER_H_MM),
                  position=mm3(0, 0, PLATEN_Z_MM - 1.0 - FORCER_H_MM / 2), wireframe=True)
    ghost_tool = scene.add_frame(f"/cell/belief/{name}/tool", show_axes=False, position=mm3(0, 0, r[2]))
    scene.add_icosphere(f"/cell/belief/{name}/tool/axis", radius=1.5 * M, color=COLOR["belief"])
    scene.add_line_segments(f"/cell/belief/{name}/tool/quill", np.array([[[0, 0, 0], [0, 0, 0.2]]]),
                            COLOR["belief"], thickness=1.5, thickness_units="screen")
    return ModuleNodes(frame, tool, ghost, ghost_tool, label)


GRID_MM = 100.0


def grid_lines(sx: float, sy: float, step: float, z: float) -> np.ndarray:
    """(N, 2, 3) m: the lines of a `step` grid over an sx x sy mm rectangle at height z."""
    xs, ys = np.arange(0.0, sx + 1e-9, step), np.arange(0.0, sy + 1e-9, step)
    seg = [[[x, 0, z], [x, sy, z]] for x in xs] + [[[0, y, z], [sx, y, z]] for y in ys]
    return np.asarray(seg, dtype=float) * M


def build(scene: viser.SceneApi, model: CellModel, truth: CellTruth, snap: dict) -> Nodes:
    """Add every node for this cell (replacing any earlier build)."""
    sc = model.scenario
    pl, cb, fx = sc.platen, sc.crossbeam, sc.fixture
    scene.remove_by_name("/cell")  # a rebuild: drop the whole earlier cell (no-op the first time)
    labels: dict[str, list] = {"Overview": [], "Cross-beam": [], "Fixture": []}  # shown with each camera preset
    scene.add_frame("/cell", show_axes=False)
    belief = scene.add_frame("/cell/belief", show_axes=False, visible=False)
    trail = scene.add_frame("/cell/trail", show_axes=False)
    sx, sy = pl.size_x_mm, pl.size_y_mm
    # platen (overhead, outline and grid) and the work surface
    # the platen as an outline and a 100 mm grid only: a surface overhead would veil the cell below
    # (plain lines and a flat box, not viser's shader grids: a software-rendered view
    # pays for every fragment of those, each frame of a motion)
    scene.add_line_segments("/cell/platen/grid", grid_lines(sx, sy, GRID_MM, PLATEN_Z_MM), (190, 198, 214),
                            thickness=1.0, thickness_units="screen")
    scene.add_line_segments("/cell/platen/outline", rectangle(0, 0, sx, sy, PLATEN_Z_MM), COLOR["platen"],
                            thickness=2.5, thickness_units="screen")
    scene.add_box("/cell/surface", color=(236, 238, 242), dimensions=mm3(sx, sy, 1.0),
                  position=mm3(sx / 2, sy / 2, -0.7), material="toon3", cast_shadow=False)

    # where +x and +y run (red x, green y, blue z; 100 mm), at the platen's origin
    scene.add_frame("/cell/axes", show_axes=True, axes_length=0.1, axes_radius=0.0025,
                    position=mm3(0, 0, PLATEN_Z_MM))
    # the keep-out around the cross-beam heads: below head height, only the aperture is open
    ylo, yhi = cb.keepout_y_mm
    cx, hx = cb.aperture_center_x_mm, cb.keepout_half_x_mm
    scene.add_line_segments("/cell/crossbeam/keepout", rectangle(cx - hx, ylo, cx + hx, yhi, 0.5),
                            (214, 120, 40), thickness=1.5, thickness_units="screen")
    # cross-beam array: true beams between their heads
    beams, belief_beams = {}, {}
    for j, b in enumerate(BEAMS):
        ang = float(truth.beam_angle[0, j])
        ends = beam_ends(truth.beam_point[0, j], ang, cx, hx - 12.0)
        seg = np.column_stack([ends, np.full(2, model.beam_z_mm)])[None] * M
        broken = bool(snap["beams"][b]["broken"])
        beams[b] = scene.add_line_segments(f"/cell/crossbeam/beam/{b}", seg, BROKEN if broken else MADE,
                                           thickness=3.0, thickness_units="screen")
        belief_beams[b] = scene.add_line_segments(f"/cell/belief/beam/{b}", seg, COLOR["belief"], thickness=1.2,
                                                  thickness_units="screen", visible=False)
        for k, e in enumerate(ends):
            scene.add_box(f"/cell/crossbeam/head/{b}{k}", color=COLOR["head"],
                          dimensions=mm3(14, 14, cb.head_clear_z_mm),
                          position=mm3(e[0], e[1], cb.head_clear_z_mm / 2), wxyz=z_quat(ang))
        labels["Cross-beam"].append(scene.add_label(f"/cell/crossbeam/label/{b}", b, visible=False,
                                                    position=mm3(ends[1][0] + 12, ends[1][1], cb.head_clear_z_mm)))
    # fixture plate (it moves rigidly with its holes) and the holes in it
    holes = truth.holes[0]
    centre = holes.mean(axis=0)
    top = fx.plate_top_mm
    hs = fx.plate_half_size_mm
    scene.add_box("/cell/fixture/plate", color=COLOR["plate"], dimensions=mm3(2 * hs[0], 2 * hs[1], top),
                  position=mm3(centre[0], centre[1], top / 2))
    hole_nodes = []
    filled = {h["hole"]: h["filled"] for h in snap["holes"]}
    for i, (hx_, hy_) in enumerate(holes):
        # a frame at the hole's axis on the plate: its children sit in local mm, so
        # micrometre offsets survive (viser skips pose updates within ~1e-5 relative)
        base = f"/cell/fixture/hole{i}"
        frame = scene.add_frame(base, show_axes=False, position=mm3(hx_, hy_, top),
                                wxyz=z_quat(float(truth.plate_rot[0])) if model.polygon else (1.0, 0.0, 0.0, 0.0))
        if model.polygon:  # a prism's hole, turned with its plate (the frame carries the turn)
            verts, faces = prism_mesh(model.hole_poly_mm, 0.3)
            scene.add_mesh_simple(f"{base}/bore", verts, faces, color=COLOR["hole"], position=mm3(0, 0, 0.05),
                                  cast_shadow=False)
            rim = polygon_loop(model.sniff_poly_mm, 0.25)
        else:
            scene.add_cylinder(f"{base}/bore", radius=model.hole_radius_mm * M, height=0.3 * M, color=COLOR["hole"],
                               position=mm3(0, 0, 0.05), cast_shadow=False)
            rim = circle(0, 0, model.hole_r_eff_mm, 0.25)
        scene.add_line_segments(f"{base}/rim", rim, COLOR["rim"], thickness=1.0, thickness_units="screen")
        labels["Fixture"].append(scene.add_label(f"{base}/label", f"hole {i}", position=mm3(0, -9, 1), visible=False))
        fit = scene.add_line_segments(f"{base}/fit", circle(0, 0, 1.0, 0.4), COLOR["fit"], thickness=2.0,
                                      thickness_units="screen", visible=False)
        edges = [scene.add_icosphere(f"{base}/edge{k}", radius=0.25 * M, color=COLOR["edge"], position=mm3(0, 0, 0.4),
                                     visible=False) for k in range(max(4, sc.strategy.hole_edge_points,
                                                                       4 + 2 * len(model.peg_poly_mm)
                                                                       if model.polygon else 0))]
        sigma = scene.add_line_segments(f"{base}/sigma", circle(0, 0, 1.0, 0.45), COLOR["sigma"], thickness=2.0,
                                        thickness_units="screen", visible=False)
        peg = add_part(scene, f"{base}/peg", model, model.peg_radius_mm, sc.peg.length_mm, COLOR["peg"],
                       position=mm3(0, 0, sc.peg.length_mm / 2 - sc.insertion.depth_mm), visible=bool(filled.get(i)))
        hole_nodes.append(HoleNodes(frame, fit, edges, peg, sigma))
    # the drawing's holes: where the controller believes them before sniffing
    for i, (nx, ny) in enumerate(model.holes_nom_mm):
        scene.add_line_segments(f"/cell/belief/nominal_hole{i}", circle(nx, ny, model.hole_r_eff_mm, top + 0.3),
                                COLOR["nominal"], thickness=1.0, thickness_units="screen")
    # parts bin
    bp = truth.bin_pick[0]
    scene.add_box("/cell/bin/tray", color=COLOR["tray"], dimensions=mm3(60, 40, sc.bin.tray_top_mm),
                  position=mm3(bp[0], bp[1], sc.bin.tray_top_mm / 2))
    tray_peg = add_part(scene, "/cell/bin/peg", model, model.peg_radius_mm, sc.peg.length_mm, COLOR["peg"],
                        position=mm3(bp[0], bp[1], sc.bin.pick_tip_z_mm + sc.peg.length_mm / 2),
                        visible=snap["parts"]["pegs_left"] > 0)
    # modules, at their true axes; their ghosts at the reported positions
    mods = {}
    for name in MODULES:
        pose = snap["modules"][name]
        r = [pose["reported_mm"][k] for k in "xyz"]
        p = [pose["true_mm"][k] for k in "xy"]
        mods[name] = _module(scene, name, model, r, p)
    g = mods["gripper"]
    scene.add_box("/cell/gripper/tool/body", color=COLOR["gripper"], dimensions=mm3(30, 30, 12),
                  position=mm3(0, 0, 29))
    for k in range(3):
        a = 2 * np.pi * k / 3
        scene.add_box(f"/cell/gripper/tool/finger{k}", color=(50, 55, 70), dimensions=mm3(3, 3, 12),
                      position=mm3(5.5 * np.cos(a), 5.5 * np.sin(a), 19))
    holding = snap["parts"]["holding"]
    g.peg = add_part(scene, "/cell/gripper/tool/peg", model, model.peg_radius_mm, sc.peg.length_mm, COLOR["peg"],
                     position=mm3(0, 0, sc.peg.length_mm / 2), visible=holding == "peg")
    g.pin = scene.add_cylinder("/cell/gripper/tool/pin", radius=model.pin_radius_mm * M, height=sc.peg.length_mm * M,
                               color=COLOR["pin"], position=mm3(0, 0, sc.peg.length_mm / 2),
                               visible=holding == "pin")
    # the sniffer tip, on its module's tool frame at its true offset
    sm = MODULES[model.sniffer_module]
    off = truth.sniffer_offset[0]
    tip = scene.add_frame(f"/cell/{sm}/tool/sniffer", show_axes=False,
                          position=mm3(off[0], off[1], model.sniffer_dz_mm))
    scene.add_cylinder(f"/cell/{sm}/tool/sniffer/tip", radius=model.sniffer_radius_mm * M, height=20 * M,
                       color=(90, 90, 100), position=mm3(0, 0, 10))
    if sm == "sniffer":
        scene.add_box("/cell/sniffer/tool/body", color=COLOR["sniffer"], dimensions=mm3(24, 24, 16),
                      position=mm3(0, 0, 28))
    spot = scene.add_cylinder(f"/cell/{sm}/tool/sniffer/spot", radius=max(model.sniffer_radius_mm, 1.0) * M,
                              height=0.3 * M, color=SPOT[snap["sniffer_reading"]], position=mm3(0, 0, -0.2))
    # beliefs about the cross-beam frame C: the sniffer's and the peg's localizations
    c_marks = {k: scene.add_icosphere(f"/cell/belief/c_{k}", radius=0.4 * M, color=COLOR["belief"], visible=False)
               for k in ("sniffer", "peg")}
    # true C origin (the N / P crossing) as a reference mark
    n, p = truth.beam_point[0, 1], truth.beam_point[0, 2]
    an, ap = truth.beam_angle[0, 1], truth.beam_angle[0, 2]
    dn, dp = np.array([np.cos(an), np.sin(an)]), np.array([np.cos(ap), np.sin(ap)])
    st = np.linalg.solve(np.column_stack([dn, -dp]), p - n)
    c = n + st[0] * dn
    scene.add_icosphere("/cell/crossbeam/C", radius=0.5 * M, color=(255, 255, 255), position=mm3(c[0], c[1],
                                                                                               model.beam_z_mm))
    labels["Cross-beam"].append(scene.add_label("/cell/crossbeam/C/label", "C", position=(0.0, 0.0, 0.004),
                                                visible=False))
    # the overview names the groups only: fewer labels (each is drawn every frame) that do not overlap
    labels["Overview"] += [mods[m].label for m in MODULES] + [
        scene.add_label("/cell/labels/crossbeam", "cross-beam M N P",
                        position=mm3(c[0], c[1] - 30, cb.head_clear_z_mm + 10)),
        scene.add_label("/cell/labels/fixture", f"fixture: holes 0-{len(holes) - 1}",
                        position=mm3(centre[0], centre[1] - hs[1] - 10, top + 5))]
    return Nodes(mods, beams, belief_beams, hole_nodes, tip, spot, belief, trail, c_marks, tray_peg, labels)
