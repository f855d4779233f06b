"""A recording as MCAP for Foxglove: JSON messages with Foxglove's JSON schemas.

Topics (every message's log_time is its simulated time, t_s x 1e9 ns):

    /scene            foxglove.SceneUpdate      the cell's geometry at t = 0 (frame `cell`, metres, z up),
                                                then the beams' colour at each switch, the held part,
                                                and each peg left in a hole
    /tf               foxglove.FrameTransforms  cell -> gripper, cell -> sniffer (the true axis at tool
                                                height, as the 3D view draws it) and cell -> {module}/reported,
                                                sampled at `fps` per simulated second and at every motion's end
    /workcell/events  workcell.Event            every recorded line, as recorded

The Foxglove channels carry Foxglove's own JSON schemas, unchanged from the npm
package @foxglove/schemas 2.1.0 (`foxglove_schemas/`), and every message
validates against them (tests/recording/test_foxglove_schemas.py); Foxglove
recognises the messages by schema name.
"""

from __future__ import annotations

import io
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from server.sessions.format import Recording
from server.sessions.playstate import Timeline
from server.view.scene import BROKEN, COLOR, MADE, PLATEN_Z_MM, beam_ends
from twin.model import BEAMS, MODULES
from twin.observe import Look
from twin.truth import true_xy

M = 1e-3
SCHEMA_DIR = Path(__file__).with_name("foxglove_schemas")  # @foxglove/schemas 2.1.0, unchanged (its README)


def foxglove_schema(name: str) -> bytes:
    """The official JSON schema of a Foxglove message, as the package ships it."""
    return (SCHEMA_DIR / f"{name}.json").read_bytes()


EVENT = {"title": "workcell.Event", "description": "One line of a Workcell Twin recording (an event of the cell's "
         "stream: type, simulated time t_s, fields with their units in their names)", "type": "object",
         "properties": {"type": {"type": "string"}, "t_s": {"type": "number"}, "seq": {"type": "integer"}},
         "required": ["type", "t_s"], "additionalProperties": True}
#: topic -> (schema name, schema as the MCAP file carries it)
TOPICS = {"/scene": ("foxglove.SceneUpdate", foxglove_schema("foxglove.SceneUpdate")),
          "/tf": ("foxglove.FrameTransforms", foxglove_schema("foxglove.FrameTransforms")),
          "/workcell/events": ("workcell.Event", json.dumps(EVENT).encode())}
#: every primitive list of a foxglove.SceneEntity: the schema requires each, so an entity sends [] for what it lacks
PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def _ns(t_s: float) -> int:
    return max(0, int(round(t_s * 1e9)))


def _stamp(t_s: float) -> dict:
    ns = _ns(t_s)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _v(x, y, z) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _pose(x=0.0, y=0.0, z=0.0, yaw: float = 0.0) -> dict:
    return {"position": _v(x, y, z), "orientation": {"x": 0.0, "y": 0.0, "z": float(np.sin(yaw / 2)),
                                                     "w": float(np.cos(yaw / 2))}}


def _c(rgb, a: float = 1.0) -> dict:
    return {"r": rgb[0] / 255, "g": rgb[1] / 255, "b": rgb[2] / 255, "a": a}


def _entity(t: float, eid: str, frame: str = "cell", **prims) -> dict:
    unknown = set(prims) - set(PRIMITIVES)
    if unknown:
        raise ValueError(f"not a primitive of foxglove.SceneEntity: {sorted(unknown)}")
    return {"timestamp": _stamp(t), "frame_id": frame, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": frame != "cell", "metadata": [], **{k: prims.get(k, []) for k in PRIMITIVES}}


def _box(p_mm, size_mm, rgb, a=1.0, yaw=0.0) -> dict:
    return {"pose": _pose(*(np.asarray(p_mm) * M), yaw=yaw), "size": _v(*(np.asarray(size_mm) * M)),
            "color": _c(rgb, a)}


def _cyl(p_mm, r_mm, h_mm, rgb, a=1.0) -> dict:
    d = 2 * r_mm * M
    return {"pose": _pose(*(np.asarray(p_mm) * M)), "size": _v(d, d, h_mm * M), "bottom_scale": 1.0,
            "top_scale": 1.0, "color": _c(rgb, a)}


def _line(pts_mm, rgb, loop=False, thickness=2.0) -> dict:
    return {"type": 1 if loop else 0, "pose": _pose(), "thickness": thickness, "scale_invariant": True,
            "points": [_v(*(np.asarray(p) * M)) for p in pts_mm], "color": _c(rgb),
            "colors": [], "indices": []}  # one colour for the whole line; points in order (the schema's defaults)


def _text(p_mm, text: str) -> dict:
    return {"pose": _pose(*(np.asarray(p_mm) * M)), "billboard": True, "font_size": 14.0, "scale_invariant": True,
            "color": _c((30, 30, 30)), "text": text}


class _Scene:
    """The cell's entities, from the recorded scenario's model and hidden truth."""

    def __init__(self, tl: Timeline):
        self.tl, self.model, self.truth = tl, tl.cell.model, tl.cell.truth
        self.sc = self.model.scenario

    def beam(self, t: float, j: int, broken: bool) -> dict:
        cb = self.sc.crossbeam
        ends = beam_ends(self.truth.beam_point[0, j], float(self.truth.beam_angle[0, j]), cb.aperture_center_x_mm,
                         cb.keepout_half_x_mm - 12.0)
        pts = [(e[0], e[1], self.model.beam_z_mm) for e in ends]
        return _entity(t, f"beam/{BEAMS[j]}", lines=[_line(pts, BROKEN if broken else MADE, thickness=3.0)],
                       texts=[_text((ends[1][0] + 12, ends[1][1], cb.head_clear_z_mm), BEAMS[j])])

    def static(self) -> list[dict]:
        sc, m, tr = self.sc, self.model, self.truth
        sx, sy = sc.platen.size_x_mm, sc.platen.size_y_mm
        corners = [(0, 0, PLATEN_Z_MM), (sx, 0, PLATEN_Z_MM), (sx, sy, PLATEN_Z_MM), (0, sy, PLATEN_Z_MM)]
        out = [_entity(0, "platen", lines=[_line(corners, COLOR["platen"], loop=True)]),
               _entity(0, "surface", cubes=[_box((sx / 2, sy / 2, -0.5), (sx, sy, 1.0), (236, 238, 242))])]
        out += [self.beam(0.0, j, False) for j in range(len(BEAMS))]
        holes = tr.holes[0]
        c, hs, top = holes.mean(axis=0), sc.fixture.plate_half_size_mm, sc.fixture.plate_top_mm
        prims = {"cubes": [_box((c[0], c[1], top / 2), (2 * hs[0], 2 * hs[1], top), COLOR["plate"])],
                 "cylinders": [_cyl((x, y, top + 0.05), m.hole_radius_mm, 0.3, COLOR["hole"]) for x, y in holes],
                 "texts": [_text((x, y - 9, top + 1), f"hole {i}") for i, (x, y) in enumerate(holes)]}
        out.append(_entity(0, "fixture", **prims))
        bp = tr.bin_pick[0]
        out.append(_entity(0, "bin", cubes=[_box((bp[0], bp[1], sc.bin.tray_top_mm / 2), (60, 40, sc.bin.tray_top_mm),
                                                 COLOR["tray"])]))
        for name in MODULES:
            body = _cyl((0, 0, 29), 15, 12, COLOR[name])
            quill = _cyl((0, 0, 35 + 90), 8, 180, COLOR["quill"], 0.6)
            out.append(_entity(0, name, frame=name, cylinders=[body, quill], texts=[_text((0, 0, 230), name)]))
        return out

    def held(self, t: float, holding: str) -> dict:
        sc = self.sc
        if holding in ("peg", "pin"):
            r = self.model.peg_radius_mm if holding == "peg" else self.model.pin_radius_mm
            return _entity(t, "gripper/held", frame="gripper",
                           cylinders=[_cyl((0, 0, sc.peg.length_mm / 2), r, sc.peg.length_mm, COLOR[holding])])
        return _entity(t, "gripper/held", frame="gripper")

    def peg_in_hole(self, t: float, ev: dict) -> dict:
        sc, h = self.sc, int(ev["hole"])
        x, y = self.truth.holes[0, h] + np.asarray(ev.get("miss_um", [0.0, 0.0])) * 1e-3
        z = sc.fixture.plate_top_mm - sc.insertion.depth_mm + sc.peg.length_mm / 2
        return _entity(t, f"hole{h}/peg", cylinders=[_cyl((x, y, z), self.model.peg_radius_mm, sc.peg.length_mm,
                                                          COLOR["peg"])])


def _transforms(tl: Timeline, t: float) -> dict:
    out = []
    for name in MODULES:
        r = tl.tracks[name].at(t)
        p = true_xy(tl.cell.truth, MODULES.index(name), np.asarray(r[:2], dtype=float)[None, None])[0, 0]
        for child, (x, y) in ((name, p), (f"{name}/reported", r[:2])):
            out.append({"timestamp": _stamp(t), "parent_frame_id": "cell", "child_frame_id": child,
                        "translation": _v(x * M, y * M, r[2] * M), "rotation": {"x": 0.0, "y": 0.0, "z": 0.0,
                                                                                "w": 1.0}})
    return {"transforms": out}


def to_mcap(rec: Recording, fps: float = 20.0) -> tuple[bytes, dict[str, Any]]:
    tl = Timeline(rec)
    scene = _Scene(tl)
    msgs: list[tuple[float, int, str, dict]] = []  # (t, order, topic, message)
    msgs.append((0.0, 0, "/scene", {"deletions": [], "entities": scene.static()
                                    + [scene.held(0.0, tl.start["parts"].get("holding_true", "none"))]}))
    sample = set(np.round(np.arange(0.0, tl.duration_s, 1.0 / fps), 9).tolist()) | {tl.duration_s}
    look = Look.from_snapshot(tl.start)  # the one fold of the stream (`twin.observe`), as the views use
    for i in tl.order:  # state changes in time order
        ev, t = tl.events[i], tl.times[i]
        kind = ev.get("type")
        beams_before, holding_before, filled_before = look.beams(), look.holding, set(look.filled)
        look.apply(ev)
        if kind in ("motion", "dwell", "path"):
            sample.add(round(t, 9))
            sample.add(round(min(tl.duration_s, max(t, _end(ev))), 9))
        for j, b in enumerate(BEAMS):
            if look.beams()[b] != beams_before[b]:
                msgs.append((t, 1, "/scene", {"deletions": [], "entities": [scene.beam(t, j, look.beams()[b])]}))
        if look.holding != holding_before:
            msgs.append((t, 1, "/scene", {"deletions": [], "entities": [scene.held(t, look.holding)]}))
        if kind == "insertion" and look.filled != filled_before:
            msgs.append((t, 1, "/scene", {"deletions": [], "entities": [scene.peg_in_hole(t, ev)]}))
    for t in sorted(sample):
        msgs.append((t, 0, "/tf", _transforms(tl, t)))
    for i, ev in enumerate(tl.events):
        msgs.append((tl.times[i], 2, "/workcell/events", ev))
    msgs.sort(key=lambda m: (m[0], m[1]))
    buf = io.BytesIO()
    w = Writer(buf, compression=CompressionType.ZSTD)
    w.start(profile="", library="workcell-twin")
    channels = {}
    for topic, (name, schema) in TOPICS.items():
        sid = w.register_schema(name=name, encoding="jsonschema", data=schema)
        channels[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
    h = rec.header
    w.add_metadata("workcell.recording", {"id": rec.id, "scenario": rec.scenario_name, "seed": str(rec.seed),
                                          "started_at": str(h.get("started_at")), "cut": str(rec.cut).lower(),
                                          "twin_version": str(h.get("twin_version")),
                                          "format_version": str(h.get("format_version"))})
    counts: Counter = Counter()
    for seq, (t, _, topic, msg) in enumerate(msgs):
        w.add_message(channels[topic], log_time=_ns(t), publish_time=_ns(t), sequence=seq,
                      data=json.dumps(msg, separators=(",", ":")).encode())
        counts[topic] += 1
    w.finish()
    return buf.getvalue(), {"messages": sum(counts.values()), "topics": dict(counts)}


def _end(ev: dict) -> float:
    t = float(ev.get("t_s", 0.0))
    if ev.get("type") == "path" and ev.get("times_s"):
        return float(ev["times_s"][-1])
    return t + float(ev.get("duration_s", 0.0) or 0.0)
