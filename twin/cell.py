"""The interactive cell: a batch of one, driven command by command.

It runs the same executor and strategy code as a campaign; it adds a sink
(every event, as the viewer, recorder and API see it) and an optional pacer
(real-time display, e-stop). Every report shows each estimate beside the
hidden truth and the error in um.

    cell = Cell.from_file("scenarios/paper-1993.toml", seed=7)
    cell.calibrate()
    print(cell.insert(hole=1)["outcome"])
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from . import jog, report
from .calibration import calibrate
from .crossings import localize_sniffer
from .cycle import insertion_cycle, setup
from .errors import EstopEngaged, InterlockError, StrategyError, UnknownName
from .events import CellEvent, Estimate, EstopStop, Event, InsertionResult, Listener, Pacer, Reset, to_dict
from .executor import Executor
from .gripper import open_fingers
from .listeners import Listeners
from .model import BEAMS, GRIPPER, MODULES, SNIFFER, compile_model
from .prism_strategy import sniff_polygon_hole
from .report import DEG_PER_RAD, xy_mm, xyz_mm
from .scenario import Scenario, load
from .state import HELD_NAMES, HELD_NONE, HELD_PEG, TOOL_HELD, initial_state, part_angle
from .strategy import home as home_op
from .strategy import pass_beams, pick, put_back, rise, run, sniff_hole
from .truth import draw
from .turn import check_turn, turn


class Cell:
    def __init__(self, scenario: Scenario, seed: int = 0, sink: Listener | None = None,
                 pacer: Pacer | None = None):
        self._listeners: Listeners[Event] = Listeners("event")
        self.max_motion_s: float | None = None  # a jog planned longer than this is refused (the server sets it)
        if sink:
            self._listeners.add(sink)
        self.pacer = pacer
        self.last: dict[str, Any] = {}
        self.insertions: list[dict[str, Any]] = []  # every insertion's report since the reset, in order
        self.reset(scenario, seed)

    @classmethod
    def from_file(cls, path: str | Path, seed: int = 0, **kw) -> Cell:
        return cls(load(path), seed, **kw)

    # ---- lifecycle ---------------------------------------------------------
    def subscribe(self, sink: Listener) -> Callable[[], None]:
        """Hear every later event (as a dict); returns a function that stops it."""
        return self._listeners.add(sink)

    def _emit(self, event: CellEvent) -> None:
        """Serialise once (`twin.events.to_dict`), then hand the dict to every listener."""
        if isinstance(event, EstopStop):
            self.note_stop()  # (an e-stop or a cancel cut a motion)
        self._listeners(to_dict(event))

    def reset(self, scenario: Scenario | None = None, seed: int | None = None) -> dict:
        """A fresh cell: new hidden truth from `seed`, modules at home, nothing known."""
        self.scenario = scenario or self.scenario
        self.seed = self.seed if seed is None else int(seed)
        self.model = compile_model(self.scenario)
        self.rng = np.random.default_rng(self.seed)
        self.truth = draw(self.model, self.rng, 1)
        self.state = initial_state(self.model, self.truth, self.rng)
        self.ex = Executor(self.model, self.truth, self.state, self.rng, sink=self._emit, pacer=self.pacer)
        self.last, self.insertions = {}, []
        self.stopped_part_way = False
        self._emit(Reset(0.0, self.scenario.scenario.name, self.seed))
        return self.snapshot()

    # ---- transactions --------------------------------------------------------
    def checkpoint(self) -> dict:
        """A copy of everything a command changes (state, beliefs, random stream,
        time split); `restore` puts it back, e.g. after an unexpected fault."""
        return {"state": copy.deepcopy(self.state), "rng": copy.deepcopy(self.rng.bit_generator.state),
                "last": copy.deepcopy(self.last), "insertions": list(self.insertions),
                "spent": {k: v.copy() for k, v in self.ex.spent.items()}}

    def restore(self, cp: dict) -> None:
        self.state = cp["state"]
        self.ex.st = self.state
        self.rng.bit_generator.state = copy.deepcopy(cp["rng"])
        self.last = copy.deepcopy(cp["last"])
        self.insertions = list(cp["insertions"])
        self.ex.spent.clear()
        self.ex.spent.update({k: v.copy() for k, v in cp["spent"].items()})

    @property
    def t_s(self) -> float:
        return float(self.ex.now()[0])

    # ---- names -------------------------------------------------------------
    def module_index(self, name: str) -> int:
        if name not in MODULES:
            raise UnknownName("module", name, MODULES)
        return MODULES.index(name)

    def hole_index(self, hole: int) -> int:
        if not isinstance(hole, (int, np.integer)) or not 0 <= hole < self.model.n_holes:
            raise UnknownName("hole", hole, [str(i) for i in range(self.model.n_holes)])
        return int(hole)

    # ---- commands ----------------------------------------------------------
    def jog(self, module: str, delta_mm=None, target_mm=None, speed_mm_s: float | None = None,
            dtheta_deg: float | None = None, theta_deg: float | None = None) -> dict:
        """Move one module by `delta_mm` (dx, dy, dz) or to `target_mm` (x, y, z; None
        keeps an axis). A move in both xy and z rises first, or descends last. Or turn
        the gripper's theta axis by `dtheta_deg` or to `theta_deg` (reported, deg)."""
        self.ex.sync()
        if dtheta_deg is not None or theta_deg is not None:
            m, target = self._plan_turn(module, delta_mm, target_mm, dtheta_deg, theta_deg)
            turn(self.ex, target, "jog")
            return self.module_pose(m)
        m, goal, steps, speeds = self._plan_jog(module, delta_mm, target_mm, speed_mm_s)
        for (kind, target), v in zip(steps, speeds):
            if kind == "xy":
                self.ex.move(m, xy=target, speed=v, cat="jog")
            else:
                self.ex.move(m, z=target, speed=v, cat="jog")
        return self.module_pose(m)

    def _plan_jog(self, module: str, delta_mm, target_mm, speed_mm_s):
        """(module index, goal, legs, speeds) of a jog, every leg checked (its speed, its
        duration, the interlocks) before the first moves: a refused jog moves nothing."""
        m = self.module_index(module)
        goal, steps, speeds = jog.plan(self.scenario.motion, self.state.r[0, m].copy(), delta_mm, target_mm,
                                       speed_mm_s, self.max_motion_s)
        self.ex.check_moves(m, steps)
        return m, goal, steps, speeds

    def _plan_turn(self, module: str, delta_mm, target_mm, dtheta_deg, theta_deg) -> tuple[int, float]:
        """(module, target theta rad) of a theta jog, checked against the interlocks."""
        m = self.module_index(module)
        if m != GRIPPER:
            raise ValueError("only the gripper has a theta axis")
        if delta_mm is not None or target_mm is not None:
            raise ValueError("a theta jog is dtheta_deg or theta_deg alone (no xy or z move with it)")
        target = jog.theta_goal(float(self.state.theta[0, 0]), dtheta_deg, theta_deg)
        check_turn(self.ex, self.ex.moving(GRIPPER) & (target != self.state.theta[:, 0]))
        return m, target

    def check_jog(self, module: str, delta_mm=None, target_mm=None, speed_mm_s: float | None = None,
                  dtheta_deg: float | None = None, theta_deg: float | None = None) -> dict:
        """Would this jog be allowed? Nothing moves: its target, and the interlock's reason
        if it would be refused (the console previews a jog before it is sent)."""
        if dtheta_deg is not None or theta_deg is not None:
            here = xyz_mm(self.state.r[0, self.module_index(module)])  # a turn moves no axis
            try:
                _, target = self._plan_turn(module, delta_mm, target_mm, dtheta_deg, theta_deg)
            except InterlockError as err:
                return {"module": module, "allowed": False, "reason": str(err), "target_mm": here}
            return {"module": module, "allowed": True, "reason": None, "target_mm": here,
                    "target_theta_deg": round(float(np.degrees(target)), 6)}
        try:
            _, goal, _, _ = self._plan_jog(module, delta_mm, target_mm, speed_mm_s)
        except InterlockError as err:
            goal = jog.goal(self.state.r[0, self.module_index(module)], delta_mm, target_mm)
            return {"module": module, "allowed": False, "reason": str(err), "target_mm": xyz_mm(goal)}
        return {"module": module, "allowed": True, "reason": None, "target_mm": xyz_mm(goal)}

    def calibrate(self, module: str = "gripper", points_per_beam: int | None = None) -> dict:
        m = self.module_index(module)
        if points_per_beam is not None and not 2 <= points_per_beam <= 50:
            raise ValueError("points_per_beam must be in [2, 50]")
        self.ex.sync()
        run(calibrate(self.ex, m, points_per_beam))
        self.state.estimates.pop("sniffer", None)  # a new C frame: earlier localizations are void
        self.state.estimates.pop("peg", None)
        self.last.pop("sniffer", None)
        self.last.pop("peg", None)
        self.last["calibration"] = self.calibration_report()
        self._emit(Estimate(self.t_s, "calibration", self.last["calibration"]))
        return self.last["calibration"]

    def calibration_report(self) -> dict | None:
        return report.calibration(self.truth, self.model, self.state)

    def localize_sniffer(self) -> dict:
        self._need_calibration()
        self.ex.sync()
        est = run(localize_sniffer(self.ex))
        if not self.model.fig3:
            run(home_op(self.ex, SNIFFER, "setup"))
        return self._report_sniffer(est)

    def _publish(self, key: str, rep: dict) -> dict:
        """An estimate's report: kept as the last of its kind, and heard by every listener."""
        self.last[key] = rep
        self._emit(Estimate(self.t_s, rep["what"], rep))
        return rep

    def _report_sniffer(self, est) -> dict:
        return self._publish("sniffer", report.sniffer(self.truth, self.model, self.state, est))

    def pick(self) -> dict:
        self.ex.sync()
        run(pick(self.ex))
        run(rise(self.ex, GRIPPER, "transport"))
        st = self.state
        return {**self.module_pose(GRIPPER), "holding": HELD_NAMES[int(st.gripped[0])],
                "holding_true": HELD_NAMES[int(st.held[0])]}

    def localize_peg(self) -> dict:
        """Pass the held peg (picking one first if the gripper is empty) through the beams."""
        self._need_calibration()
        self.ex.sync()
        if self.state.gripped[0] == HELD_NONE:
            run(pick(self.ex))
        if self.state.gripped[0] != HELD_PEG:
            raise InterlockError("localize peg: the gripper holds no peg")
        est = run(pass_beams(self.ex, TOOL_HELD, "localization", strict=False))
        if not est["seen"][0]:
            run(rise(self.ex, GRIPPER, "transport"))
            raise StrategyError("localize peg: the pass saw no peg: the pick missed it (the gripper is empty)")
        if not est["ok"][0]:
            run(rise(self.ex, GRIPPER, "transport"))
            raise StrategyError("the pass saw fewer than six beam switches: is a part held, "
                                "and does the aperture see it?")
        run(rise(self.ex, GRIPPER, "transport"))
        self.state.estimates["peg"] = est
        return self._report_peg(est)

    def _report_peg(self, est) -> dict:
        return self._publish("peg", report.peg(self.truth, self.model, self.state, est))

    def localize_hole(self, hole: int, guess_mm=None) -> dict:
        h = self.hole_index(hole)
        self.ex.sync()
        guess = None if guess_mm is None else np.asarray(guess_mm, dtype=float)[None, :2]
        with self._sniff_trace() as path:
            if self.model.polygon:
                if guess is not None:
                    raise ValueError("a polygonal hole is sniffed from the controller's own guess (no guess_mm)")
                est = run(sniff_polygon_hole(self.ex, np.array([h])))
            else:
                est = run(sniff_hole(self.ex, np.array([h]), guess))
        if not self.model.fig3:
            run(home_op(self.ex, SNIFFER, "sniffer_travel"))
        return self._report_hole(h, est, path)

    @contextmanager
    def _sniff_trace(self):
        """The sniffer's reported xy path while it sniffs (the spiral, the edge pattern),
        heard from the cell's own events while the block runs."""
        path: list[list[float]] = []
        name = MODULES[self.model.sniffer_module]

        def hear(ev: dict) -> None:
            if ev.get("module") != name:
                return
            if ev.get("type") == "path":
                path.extend(p[:2] for p in ev["points_mm"])
            elif ev.get("type") == "motion" and ev.get("category") == "sniffing":
                if not path:
                    path.append(ev["from_mm"][:2])
                path.append(ev["to_mm"][:2])
        stop = self.subscribe(hear)
        try:
            yield path
        finally:
            stop()

    def _report_hole(self, h: int, est, path: list | None = None) -> dict:
        rep = report.hole(self.truth, self.model, self.state, h, est, path)
        self.state.estimates.setdefault("holes", {})[h] = est
        return self._publish(f"hole:{h}", rep)

    def insert(self, hole: int) -> dict:
        """The paper's whole cycle into `hole`: sniffer localized first if needed,
        hole sniffed, peg picked and localized in passing, dead-reckoning insertion."""
        h = self.check_insert(hole)
        kind = self.scenario.strategy.kind
        self.ex.sync()
        if kind != "baseline" and "sniffer" not in self.state.estimates:
            setup(self.ex)
            self._report_sniffer(self.state.estimates["sniffer"])
        with self._sniff_trace() as path:
            res = insertion_cycle(self.ex, np.array([h]))
        rep = report.insertion(self.truth, self.model, self.scenario, self.state, h, res, len(self.insertions) + 1)
        if kind != "baseline":
            rep["hole_estimate"] = self._report_hole(h, res["hole"], path)
            rep["peg_estimate"] = self._report_peg(res["peg"])
            rep["sniffer_estimate"] = self.last.get("sniffer")
        self.last["insertion"] = rep
        self.insertions.append(rep)
        self._emit(InsertionResult(self.t_s, rep))
        return rep

    def check_insert(self, hole: int, now: bool = True) -> int:
        """Refuse an insertion that could not start (InterlockError, UnknownName);
        returns the hole's index. `now=False` checks only what no earlier command
        can change (the hole, its being filled, the calibration), for a job queued
        behind others."""
        h = self.hole_index(hole)
        if self.state.filled[0, h]:
            raise InterlockError(f"insert: hole {h} is already filled")
        if self.scenario.strategy.informed and "calibration" not in self.state.estimates:
            raise InterlockError("insert: the beams are not calibrated: run a beam calibration first")
        if now:
            held = HELD_NAMES[int(self.state.gripped[0])]
            if held != "none":
                raise InterlockError(f"insert: the gripper already holds a {held}; put it back first")
            if self.state.pegs_left[0] <= 0:
                raise InterlockError("insert: the parts bin is empty")
        return h

    def put_back(self) -> dict:
        """Return whatever the gripper holds to the parts bin."""
        self.ex.sync()
        run(put_back(self.ex))
        return self.module_pose(GRIPPER)

    def recover(self, home: bool = False) -> dict:
        """After a cycle stopped part way (an e-stop, a fault): raise both tools to the
        safe height, return a held peg to the bin (a held calibration pin to its
        holder), and, with `home`, send both modules home. What it did is reported."""
        self.ex.sync()
        did: list[str] = []
        left = self.left_mid_cycle()
        for name in left["lowered"]:
            run(rise(self.ex, MODULES.index(name), "recover"))
            did.append(f"raised the {name}")
        held = left["holding"]
        if held == "peg":
            run(put_back(self.ex))
            did.append("put the peg back in the bin")
        elif held == "pin":
            self.ex.dwell(GRIPPER, self.scenario.motion.gripper_s, "recover", "put back calibration pin")
            open_fingers(self.ex, into_bin=False)
            did.append("put the calibration pin back")
        if home:
            for m in (SNIFFER, GRIPPER):
                run(home_op(self.ex, m, "recover"))
            did.append("homed both modules")
        self.stopped_part_way = False
        return {"did": did or ["nothing: the cell was clear"], **{MODULES[m]: self.module_pose(m)
                                                                  for m in (GRIPPER, SNIFFER)}}

    def note_stop(self) -> None:
        """A stop (the e-stop engaged; an e-stop or a cancel cutting a motion): what it
        leaves, if anything, is a cycle left part way (`left_mid_cycle`'s `stopped`),
        decided now, from the cell as the stop leaves it."""
        self.stopped_part_way = self.left_mid_cycle()["needed"]

    def settle_stop(self) -> None:
        """After a command: once nothing is left to recover, a stop before it is
        behind the cell (a tool a later jog lowers is no cycle left part way)."""
        if not self.left_mid_cycle()["needed"]:
            self.stopped_part_way = False

    def left_mid_cycle(self) -> dict[str, Any]:
        """What a stopped cycle leaves for `recover`: the tools below the safe
        height, the part the gripper (the controller believes it) holds, whether
        any (`needed`), and whether a stop left them (`stopped`: see `note_stop`;
        cleared by a reset, a recover, or a command that leaves nothing)."""
        safe = self.scenario.modules.safe_z_mm - 1e-9
        lowered = [MODULES[m] for m in (GRIPPER, SNIFFER) if self.state.r[0, m, 2] < safe]
        held = HELD_NAMES[int(self.state.gripped[0])]
        needed = bool(lowered) or held != "none"
        return {"lowered": lowered, "holding": held, "needed": needed, "stopped": self.stopped_part_way and needed}

    def _need_calibration(self) -> None:
        if "calibration" not in self.state.estimates:
            raise InterlockError("the beams are not calibrated: run a beam calibration first")

    # ---- state ---------------------------------------------------------------
    def module_pose(self, m: int) -> dict:
        st = self.state
        r = st.r[0, m]
        p = st.p_true[0, m] + st.eps[0, m]
        pose = {"module": MODULES[m], "reported_mm": {"x": float(r[0]), "y": float(r[1]), "z": float(r[2])},
                "true_mm": {"x": float(p[0]), "y": float(p[1]), "z": float(r[2])}, "t_s": self.t_s}
        if m == GRIPPER and self.model.polygon:  # its theta axis: reported, and truly
            pose["theta_deg"] = {"reported": round(float(np.degrees(st.theta[0, 0])), 6),
                                 "true": round(float(np.degrees(st.theta[0, 1])), 6)}
        return pose

    def snapshot(self) -> dict:
        """The whole state, for the API and the console."""
        st, tr, m = self.state, self.truth, self.model
        blocked = st.blocked[0].any(axis=0)
        sniff_mod = m.sniffer_module
        in_range = bool(self.ex.in_range(st.r[:, sniff_mod, 2])[0])
        reading = "out_of_range" if not in_range else ("hole" if st.sniff[0] >= 0 else "surface")
        modules = {MODULES[i]: self.module_pose(i) for i in (GRIPPER, SNIFFER)}
        modules["gripper"]["holding"] = HELD_NAMES[int(st.gripped[0])]  # what the controller believes
        modules["gripper"]["holding_true"] = HELD_NAMES[int(st.held[0])]
        tip = st.p_true[0, sniff_mod] + st.eps[0, sniff_mod] + tr.sniffer_offset[0]
        modules["sniffer"]["tip_true_mm"] = xy_mm(tip)
        modules["sniffer"]["mount"] = self.scenario.sniffer.mount
        return {
            "scenario": self.scenario.scenario.name, "seed": self.seed, "t_s": self.t_s,
            "modules": modules,
            "beams": {name: {"broken": bool(blocked[j]),
                             "true_angle_deg": round(float(tr.beam_angle[0, j] * DEG_PER_RAD), 6),
                             "true_point_mm": xy_mm(tr.beam_point[0, j])} for j, name in enumerate(BEAMS)},
            "sniffer_reading": reading,
            "calibration": self.calibration_report(),
            "parts": {"pegs_left": int(st.pegs_left[0]), "holding": HELD_NAMES[int(st.gripped[0])],
                      "holding_true": HELD_NAMES[int(st.held[0])],
                      "grasp_true_mm": xy_mm(st.grasp[0]),
                      **({"part_true_deg": round(float(np.degrees(part_angle(tr, st)[0])), 6)} if m.polygon else {}),
                      "bin_pick_true_mm": xy_mm(tr.bin_pick[0]),
                      "bin_pick_guess_mm": xy_mm(m.crossing_nom_mm + st.guess_pick_c[0])},
            "holes": [{"hole": i, "nominal_mm": xy_mm(m.holes_nom_mm[i]), "true_mm": xy_mm(tr.holes[0, i]),
                       "guess_mm": xy_mm(m.crossing_nom_mm + st.guess_holes_c[0, i]),
                       "filled": bool(st.filled[0, i]), "diameter_true_mm": round(2 * m.hole_radius_mm, 6)}
                      for i in range(m.n_holes)],
            "estimates": self.last,
            "recovery": self.left_mid_cycle(),
        }


__all__ = ["Cell", "EstopEngaged", "InterlockError"]
