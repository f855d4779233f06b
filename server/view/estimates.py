"""Drawing the controller's estimates where they lie in the true cell.

An estimate is a reported position of some module (the reported position at
which a tool is over a hole, or at C's origin). Where it lies is where that
module's tool truly is when it reports it: `twin.truth.true_xy` of the estimate
plus the tool's true offset. So a drawn estimate is off the true object by the
estimate's error (um), which `view_gui.target_svg` and the console magnify."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from server.view.scene import M, Nodes, beam_ends, circle, ellipse, mm3, polygon_loop, z_quat
from twin.model import BEAMS, MODULES, CellModel
from twin.polygon import rotate
from twin.truth import CellTruth

#: the hole's 1-sigma ellipse is drawn this many times its size (a few um in a 6 mm hole)
SIGMA_MAGNIFY = 100.0

World = Callable[[str, np.ndarray], np.ndarray]  # (module, reported xy (N, 2)) -> true axis xy (N, 2), mm


def draw_hole_estimate(nodes: Nodes, model: CellModel, truth: CellTruth, world: World, rep: dict) -> None:
    """The fitted circle, the detected edge points and the centre's 1-sigma ellipse
    (x SIGMA_MAGNIFY), in the hole's own frame."""
    sm = MODULES[model.sniffer_module]
    h = int(rep["hole"])
    off = truth.sniffer_offset[0]
    origin = truth.holes[0, h]  # the hole frame's origin: its children are local
    est = np.array([[rep["estimate"]["x_mm"], rep["estimate"]["y_mm"]]])
    # a prism's hole frame is turned with its plate: world offsets into it
    turn = float(truth.plate_rot[0]) if model.polygon else 0.0
    local = lambda d: d @ np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])  # noqa: E731
    c = local(world(sm, est)[0] + off - origin)
    hole = nodes.holes[h]
    if "angle" in rep:  # the fitted walls (the level set the spot flips on), at the fitted angle
        a = np.radians(rep["angle"]["estimate_deg"] - rep["angle"]["truth_deg"])  # in the hole's frame
        hole.fit.points = polygon_loop(rotate(model.sniff_poly_mm, a) + c, 0.4).astype(np.float32)
    else:
        hole.fit.points = circle(c[0], c[1], rep["diameter"]["estimate_mm"] / 2, 0.4).astype(np.float32)
    hole.fit.visible = True
    el = rep.get("ellipse_um")
    if el:  # the fit's own uncertainty of the centre, magnified, about the fitted centre
        k = SIGMA_MAGNIFY * 1e-3
        hole.sigma.points = ellipse(c[0], c[1], el["major"] * k, el["minor"] * k,
                                    np.radians(el["angle_deg"]) - turn, 0.45).astype(np.float32)
    hole.sigma.visible = bool(el)
    edges = np.array([[e["x_mm"], e["y_mm"]] for e in rep.get("edges_mm", [])])
    if len(edges):
        for node, p in zip(hole.edges, local(world(sm, edges) + off - origin)):
            node.position = mm3(p[0], p[1], 0.4)
            node.visible = True
    for node in hole.edges[len(edges):]:  # (a pattern of fewer points than the most a hole shows)
        node.visible = False


def draw_c_estimate(nodes: Nodes, model: CellModel, truth: CellTruth, world: World, rep: dict,
                    grasp: np.ndarray) -> None:
    """Where a localized tool (the sniffer tip, the held peg) puts C's origin."""
    what = rep["what"]
    module = MODULES[model.sniffer_module] if what == "sniffer" else "gripper"
    off = truth.sniffer_offset[0] if what == "sniffer" else grasp
    est = np.array([[rep["estimate"]["x_mm"], rep["estimate"]["y_mm"]]])
    p = world(module, est)[0] + off
    mark = nodes.c_marks[what]
    mark.position = mm3(p[0], p[1], model.beam_z_mm)
    mark.visible = True


def draw_calibration(nodes: Nodes, model: CellModel, truth: CellTruth, rep: dict) -> None:
    """The fitted beams: each true line turned by its angle error and shifted along
    its normal by its offset error (the calibration report's own definitions)."""
    cb = model.scenario.crossbeam
    for j, b in enumerate(BEAMS):
        info = (rep.get("beams") or {}).get(b)
        if not info:
            continue
        th = float(truth.beam_angle[0, j])
        n = np.array([-np.sin(th), np.cos(th)])
        p = truth.beam_point[0, j] + n * info["offset_error_um"] * 1e-3
        ends = beam_ends(p, th + info["angle_error_mrad"] * 1e-3, cb.aperture_center_x_mm, cb.keepout_half_x_mm - 12.0)
        seg = np.column_stack([ends, np.full(2, model.beam_z_mm + 0.3)])[None] * M
        nodes.belief_beams[b].points = seg.astype(np.float32)
        nodes.belief_beams[b].visible = True


def fill_hole(nodes: Nodes, model: CellModel, ins: dict, truth: CellTruth | None = None,
              part_deg: float = 0.0) -> None:
    """A peg left in its hole (an `insertion` event that inserted), at the miss; a prism
    at its true angle (`part_deg`), in the hole's frame, which is turned with its plate."""
    if not ins.get("inserted"):
        return
    sc = model.scenario
    d = np.asarray(ins["miss_um"]) * 1e-3
    node = nodes.holes[int(ins["hole"])].peg
    if model.polygon and truth is not None:
        turn = float(truth.plate_rot[0])
        c, s = np.cos(turn), np.sin(turn)
        d = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        node.wxyz = z_quat(np.radians(part_deg) - turn)
    node.position = mm3(d[0], d[1], sc.peg.length_mm / 2 - sc.insertion.depth_mm)
    node.visible = True
