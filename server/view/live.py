"""The live 3D view: an adapter from the cell's event stream to viser handles.

    view = CellView(cell, port=0)        # starts a viser server on a free port
    bus.subscribe(view.handle)           # every event of the cell's stream
    ...; cell.reset(); view.set_cell(cell)
    print(view.url); view.close()

Scene units are metres (the twin's mm x 1e-3), z up. What is drawn is the
TRUTH: each module at the true position of its axis for its reported position
(`twin.truth.true_xy`, a pure map of the static truth), the true beams, holes,
tool offsets and grasp. Where the controller believes things are (modules at
their reported positions, the drawing's holes, the calibrated beams, the
localizations of C) is a group toggled from the panel ("Controller belief"),
by each viewer for itself (`view_gui.Display`), as the tool paths are.
Micrometre errors get a magnified inset in the panel (`view_gui.target_svg`).

`handle` only queues the event (and, at a reset in place, the cell's
snapshot), so it never slows the cell down. What the cell looks like (beams,
the sniffer's reading, what the gripper holds and at which offset, filled
holes, estimates) is the one fold of the stream, `twin.observe.Look`, the same
the playback and the MCAP export use; nothing here reads the live cell behind
the stream. A frame thread (`fps`) drains the queue, advances the shown
simulated time (`view_timeline.SimClock`), and applies one frame of pose /
colour / visibility updates inside `server.atomic()`. Geometry is added once
per build (`view_scene.build`).
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from server.view.door import ViewerDoor, guarded_server
from server.view.estimates import draw_c_estimate, draw_calibration, draw_hole_estimate, fill_hole
from server.view.gui import Display, build_gui, camera_presets, errors_markdown, on_camera, status_markdown, target_svg
from server.view.scene import BROKEN, COLOR, MADE, SPOT, M, Nodes, build, mm3, show_labels, z_quat
from server.view.timeline import INSTANT, SimClock, Track, movement_from
from server.view.trail import Trail
from twin.model import BEAMS, MODULES
from twin.observe import Look
from twin.polygon import miters, rotate
from twin.truth import true_xy

log = logging.getLogger("workcell.view")
#: a beam break shorter than this (wall s) stays red this long, so a pass is seen
BREAK_HOLD_S = 0.25
MAX_SHOTS = 50


def _pace(time_scale) -> float | None:
    if time_scale is None:
        return None
    if time_scale == "instant":
        return INSTANT
    return float(time_scale)


class CellView:
    def __init__(self, cell, host: str = "127.0.0.1", port: int = 0, *, time_scale: float | str | None = None,
                 fps: float = 30.0, animate: bool = True, clock: Callable[[], float] = time.monotonic,
                 door: ViewerDoor | None = None):
        """`time_scale`: the server's pacing (sim s per wall s, or "instant"); None
        estimates it from event arrivals. `animate=False` runs no frame thread
        (tests call `step`). `door`: who may connect (`server.view.door`; by
        default the loopback names and `host`, from pages of those names)."""
        self.door = door or ViewerDoor.for_viewer(host)
        self.server = guarded_server(host, port, self.door)
        # no shadow pass and no environment map: each frame of a motion renders the scene
        # once, which halves its cost where WebGL runs in software (the console's test machine)
        self.server.scene.configure_default_lights(cast_shadow=False)
        self.server.scene.configure_environment_map(None)
        self.host, self.port = host, self.server.get_port()
        self.url = f"http://{host}:{self.port}"
        self._wall = clock
        self._lock = threading.RLock()
        self._inbox: deque[tuple[float, str, Any, Any]] = deque()
        self.clock = SimClock(_pace(time_scale))
        self.frames = 0
        self._cell = None
        self._frame_wall = 0.0
        self._since_build = 0
        self.gui = build_gui(self.server)
        self.displays: dict[int, Display] = {}  # each connected viewer's own toggles, by client id
        self.server.on_client_connect(self._joined)
        self.server.on_client_disconnect(lambda client: self.displays.pop(client.client_id, None))
        self.gui.clear.on_click(lambda _: self._inbox.append((self._wall(), "clear", None, None)))
        self._presets: dict = {}
        on_camera(self.gui, lambda: self._presets, self._labels_for)
        self._stop = threading.Event()
        self._period = 1.0 / fps
        self._thread: threading.Thread | None = None
        self.set_cell(cell)
        if animate:
            self._thread = threading.Thread(target=self._run, name="cell-view", daemon=True)
            self._thread.start()

    # ---- the adapter's inputs (any thread) ------------------------------------------
    def handle(self, event: dict) -> None:
        """Queue one event of the cell's stream. Cheap, thread-safe, never raises."""
        try:
            extra = None
            kind = event.get("type")
            cell = self._cell
            if kind == "reset" and cell is not None and cell.model is not getattr(self, "model", None):
                extra = self._capture(cell)  # this cell was reset in place (a new cell comes by set_cell)
            self._inbox.append((self._wall(), "event", event, extra))
        except Exception:  # the view must never break a command
            log.exception("viewer: could not queue event %r", event.get("type"))

    def set_cell(self, cell) -> None:
        """Show `cell` (after a reset, a new cell, or a rollback): rebuild the static
        geometry and the state from its snapshot."""
        self._cell = cell
        self._inbox.append((self._wall(), "build", self._capture(cell), None))
        if self._thread is None or threading.current_thread() is not self._thread:
            self.step()

    @staticmethod
    def _capture(cell) -> dict:
        return {"model": cell.model, "truth": cell.truth, "snap": cell.snapshot()}

    @property
    def time_scale(self) -> float | None:
        """The pacing the view assumes (sim s per wall s; inf: instant; None: estimated)."""
        return self.clock.fixed

    @time_scale.setter
    def time_scale(self, value: float | str | None) -> None:
        self.clock.fixed = _pace(value)

    def _joined(self, client) -> None:
        self.displays[client.client_id] = Display(client, self.gui)

    def close(self) -> None:
        self._stop_thread()
        self.server.stop()

    def _stop_thread(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=2.0)
            self._thread = None

    # ---- frames -------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self.step()
            except Exception:
                log.exception("viewer frame failed")
            self._stop.wait(max(0.0, self._period - (time.monotonic() - t0)))

    def step(self, wall: float | None = None) -> float:
        """Drain the queue and draw one frame; returns the simulated time shown."""
        with self._lock:
            while self._inbox:
                w, what, item, extra = self._inbox.popleft()
                try:
                    if what == "event":
                        self._ingest(w, item, extra)
                    elif what == "build":
                        self._build(w, item)
                    elif what == "clear":
                        self._clear_trails()
                except Exception:  # one malformed event must not stall the view
                    log.exception("viewer: could not apply %s %r", what, item.get("type") if what == "event" else "")
            if not hasattr(self, "nodes"):
                return 0.0
            wall = self._wall() if wall is None else wall
            self._frame_wall = wall
            t = self.clock.now(wall)
            with self.server.atomic():
                self._apply_due(t)
                self._render(t, wall)
            self.frames += 1
            return t

    def settle(self) -> float:
        """Show the end state of everything received (tests, screenshots)."""
        with self._lock:
            self.step()
            self.clock.t = self.clock.horizon
            self.clock._anchor = (self._wall(), self.clock.t)
            self._status_at = float("-inf")
            return self.step()

    # ---- state from events ------------------------------------------------------------------
    def _build(self, wall: float, cap: dict) -> None:
        if (getattr(self, "model", None) is cap["model"] and getattr(self, "truth", None) is cap["truth"]
                and self._since_build == 0):
            return  # already built for this very state (its reset event came first)
        self._since_build = 0
        self.model, self.truth, snap = cap["model"], cap["truth"], cap["snap"]
        self.nodes: Nodes = build(self.server.scene, self.model, self.truth, snap)
        self._presets = camera_presets(self.model, self.truth)
        if not getattr(self, "_camera_set", False):
            pos, look = self._presets["Overview"]
            self.server.initial_camera.position, self.server.initial_camera.look_at = pos, look
            self.server.initial_camera.near = 0.001  # 1 mm: a close look at a hole does not slice the peg
            self._camera_set = True
        self.clock.reset(wall)
        self.clock.t = self.clock.floor = self.clock.horizon = float(snap["t_s"])
        self.clock._anchor = (wall, self.clock.t)
        self._max_end = float(snap["t_s"])
        self.tracks = {m: Track(np.array([snap["modules"][m]["reported_mm"][k] for k in "xyz"])) for m in MODULES}
        self.look = Look.from_snapshot(snap)
        self._hold = dict.fromkeys(BEAMS, 0.0)
        self.last: dict[str, dict] = {}
        self._due: list = []
        self._seq = itertools.count()
        self.shots: list[dict] = []
        self.trails = {m: Trail(self.server.scene, f"/cell/trail/{m}", COLOR[m] if m == "sniffer" else (200, 60, 200),
                                self.model.scenario.crossbeam.head_clear_z_mm) for m in MODULES}
        for m, tr in self.trails.items():
            tr.restart(self._tool_world(m, self.tracks[m].home[None])[0], self.clock.t)
        self._status_at = 0.0
        for rep in self.look.estimates.values():
            self._estimate(rep)
        for h in self.look.filled:
            self._fill({"hole": h, "inserted": True, "miss_um": [0.0, 0.0]})
        self.gui.target.content = target_svg([], self.model.scenario.hole.clearance_um,
                                             self.model.insert_margin_mm * 1e3, region=self._region())

    @property
    def grasp(self) -> np.ndarray:
        """The held part's true offset from the gripper's axis (mm), as the stream says."""
        return np.asarray(self.look.grasp_mm, dtype=float)

    @property
    def holding(self) -> str:
        return self.look.holding

    def _ingest(self, wall: float, ev: dict, extra) -> None:
        kind = ev.get("type")
        if kind == "reset":
            if extra is not None:
                self._build(wall, extra)
            return
        if not hasattr(self, "nodes"):
            return
        self._since_build += 1
        t = float(ev.get("t_s", self.clock.t))
        floor = self._max_end
        mod = ev.get("module")
        if kind in ("motion", "path", "dwell") and mod in self.tracks:
            track = self.tracks[mod]
            mv = movement_from(ev, track.last_position())
            if mv is not None:
                track.add(mv)
                self._max_end = max(self._max_end, mv.t1)
            if kind == "dwell":
                self._due_at(mv.t1 if mv else t, ev)
            self.clock.arrive(wall, floor, max(self._max_end, t))
            return
        if kind == "estop_stop" and mod in self.tracks:
            self.tracks[mod].stop(t, ev.get("at_mm"))
            self._max_end = max(max(tr.end_time for tr in self.tracks.values()), min(floor, t))
            self.clock.stopped(wall, t, max(self._max_end, t))
            return
        self.clock.arrive(wall, floor, max(self._max_end, t))
        self._due_at(t, ev)

    def _due_at(self, t: float, ev: dict) -> None:
        heapq.heappush(self._due, (t, next(self._seq), ev))

    def _apply_due(self, t: float) -> None:
        while self._due and self._due[0][0] <= t + 1e-9:
            _, _, ev = heapq.heappop(self._due)
            self._apply(ev)

    def _apply(self, ev: dict) -> None:
        self.look.apply(ev)
        kind = ev.get("type")
        if kind == "switch":
            b = ev.get("beam")
            if b in BEAMS and ev.get("state") == "broken" and not self.clock.instant:
                self._hold[b] = self._frame_wall + BREAK_HOLD_S
        elif kind == "insertion":
            self._fill(ev)
            self.shots = (self.shots + [{"hole": ev["hole"], "x_um": ev["miss_um"][0], "y_um": ev["miss_um"][1],
                                         "inserted": bool(ev["inserted"])}])[-MAX_SHOTS:]
            self.gui.target.content = target_svg(self.shots, self.model.scenario.hole.clearance_um,
                                                 float(ev.get("margin_um", self.model.insert_margin_mm * 1e3)),
                                                 region=self._region())
        elif kind in ("estimate", "insertion_result"):
            self._estimate(ev if kind == "estimate" else {**ev, "what": "insertion"})

    def _region(self) -> np.ndarray | None:
        """A prism's target: the misses that insert square to the hole, per um of margin (the
        corners' miters, turned with the plate), for the inset; None for a round hole."""
        if not self.model.polygon:
            return None
        return rotate(miters(self.model.peg_poly_mm), float(self.truth.plate_rot[0]))

    def _fill(self, ins: dict) -> None:
        fill_hole(self.nodes, self.model, ins, self.truth, self.look.part_deg)

    def _world(self, module: str, r_xy: np.ndarray) -> np.ndarray:
        """True xy (mm) of a module's axis at reported xy (N, 2)."""
        return true_xy(self.truth, MODULES.index(module), np.asarray(r_xy, dtype=float)[None])[0]

    def _tool_world(self, module: str, r: np.ndarray) -> np.ndarray:
        """True position (N, 3) mm of a module's tool tip for reported positions r (N, 3)."""
        r = np.atleast_2d(r)
        xy = self._world(module, r[:, :2])
        if module == "gripper":
            xy = xy + self.grasp  # the held part's axis (its tip is at tool height)
        elif not self.model.fig3:
            xy = xy + self.truth.sniffer_offset[0]
        return np.column_stack([xy, r[:, 2]])

    def _estimate(self, rep: dict) -> None:
        what = rep.get("what")
        if what == "insertion":
            self.last["insertion target"] = rep.get("target", {})
        elif what == "calibration":
            draw_calibration(self.nodes, self.model, self.truth, rep)
            self.last["calibration"] = rep
        elif what in ("hole", "sniffer", "peg"):
            self.last[f"hole {rep['hole']}" if what == "hole" else what] = rep
            world = self._world
            if what == "hole":
                draw_hole_estimate(self.nodes, self.model, self.truth, world, rep)
            else:
                draw_c_estimate(self.nodes, self.model, self.truth, world, rep, self.grasp)

    # ---- drawing ----------------------------------------------------------------------------------
    def _render(self, t: float, wall: float) -> None:
        n = self.nodes
        for m, track in self.tracks.items():
            r = track.at(t)
            p = self._world(m, r[None, :2])[0]
            nodes = n.modules[m]
            nodes.frame.position = mm3(p[0], p[1])
            nodes.tool.position = mm3(0, 0, r[2])
            nodes.ghost.position = mm3(r[0], r[1])
            nodes.ghost_tool.position = mm3(0, 0, r[2])
            self.trails[m].advance(track, t, lambda rr, m=m: self._tool_world(m, rr))
            track.prune(t)
        g = n.modules["gripper"]
        local = mm3(self.grasp[0], self.grasp[1], self.model.scenario.peg.length_mm / 2)
        g.peg.position = g.pin.position = local
        if self.model.polygon:  # the prism turns with the fingers (its true orientation)
            g.peg.wxyz = z_quat(np.radians(self.look.part_deg))
        g.peg.visible = self.holding == "peg"
        g.pin.visible = self.holding == "pin"
        n.tray_peg.visible = self.look.pegs_left > 0
        look_beams = self.look.beams()
        for b in BEAMS:
            broken = look_beams[b] or wall < self._hold[b]
            n.beams[b].colors = np.array(BROKEN if broken else MADE, dtype=np.uint8)
        n.spot.color = SPOT[self._reading(t)]
        if wall - self._status_at > 0.25:
            self._status_at = wall
            beams = {b: bool(np.array_equal(n.beams[b].colors, BROKEN)) for b in BEAMS}
            self.gui.status.content = status_markdown(t, self.clock.pace, beams, self._reading(t), self.holding)
            self.gui.errors.content = errors_markdown(self.last)

    def _reading(self, t: float) -> str:
        sm = MODULES[self.model.sniffer_module]
        return self.look.sniffer_reading(self.model, float(self.tracks[sm].at(t)[2]))

    def _labels_for(self, preset: str) -> None:
        with self._lock:
            if hasattr(self, "nodes"):
                show_labels(self.nodes, preset)

    def _clear_trails(self) -> None:
        if hasattr(self, "trails"):
            for m, tr in self.trails.items():
                tr.restart(self._tool_world(m, self.tracks[m].at(self.clock.t)[None])[0], self.clock.t)

    # ---- for tests and the API ---------------------------------------------------------------------
    def beam_colors(self) -> dict[str, tuple[int, int, int]]:
        with self._lock:
            return {b: tuple(int(v) for v in self.nodes.beams[b].colors) for b in BEAMS}

    def module_position_mm(self, module: str) -> np.ndarray:
        """The shown true position of a module's axis (x, y) and tool height z, mm."""
        with self._lock:
            n = self.nodes.modules[module]
            return np.array([n.frame.position[0], n.frame.position[1], n.tool.position[2]]) / M


__all__ = ["CellView"]
