"""The hosted cell: the one Cell, its pacer and e-stop, and `execute`, the only
way a command reaches it. `execute` runs in the job runner's worker thread:

  1. publishes a `command` event (name, exact parameters, caller, job id),
  2. refuses motion while the e-stop is engaged,
  3. runs the command under the state lock (the pacer lets go of the lock while
     it sleeps, so readers see the cell between motions),
  4. publishes `command_result` or `error` (with the problem body).

A twin error leaves the cell as the physics left it (an interlock refuses before
anything moves; an e-stop truncates the motion). Any other exception is a bug:
the cell is rolled back to its checkpoint from before the command."""

from __future__ import annotations

import itertools
import logging
import threading
from collections.abc import Callable
from typing import Any

from server.errors import Cancelled, CellBusy, InternalFault, problem_for
from server.hosting.bus import EventBus
from server.hosting.commands import COMMANDS
from server.hosting.jsonable import jsonable
from server.hosting.pacing import WallPacer
from server.hosting.scenarios import ScenarioRegistry
from twin.cell import Cell
from twin.errors import EstopEngaged, TwinError, UnknownName
from twin.events import Interrupted
from twin.listeners import Listeners
from twin.state import HELD_NAMES

log = logging.getLogger("workcell.server")


class LockingPacer(WallPacer):
    """A WallPacer that releases the host's state lock while it waits."""

    def __init__(self, time_scale: float | None, lock: threading.Lock):
        super().__init__(time_scale)
        self._lock = lock

    def until(self, t_s: float) -> None:
        if self.time_scale is None or self.stopping:
            return super().until(t_s)
        self._lock.release()
        try:
            super().until(t_s)
        finally:
            self._lock.acquire()


class CellHost:
    def __init__(self, bus: EventBus, scenarios: ScenarioRegistry, time_scale: float | None,
                 max_motion_s: float | None = 600.0):
        """`max_motion_s`: a jog planned to take longer is refused (`Settings.max_motion_s`)."""
        self.bus = bus
        self.max_motion_s = max_motion_s
        self.scenarios = scenarios
        self.lock = threading.Lock()  # held while cell code runs
        self.pacer = LockingPacer(time_scale, self.lock)
        self._estop = threading.Event()
        self._ids = itertools.count(1)
        self.captured: list[dict] = []
        self._observer: Callable[[dict], None] | None = None
        self.cell: Cell | None = None
        self.scenario_name = ""
        self.on_reset: Listeners[Cell] = Listeners("reset")  # a new cell (the viewer, the recorder)
        self.on_restore: Listeners[Cell] = Listeners("restore")  # the same cell, rolled back (the viewer)
        self.current: dict[str, Any] | None = None  # the running command: name, job id

    # ---- the cell ------------------------------------------------------------
    # Bus subscribers run in the publisher's thread, often the worker's while it
    # holds `lock`: a subscriber must never wait for `lock` itself.
    def _sink(self, event: dict) -> None:
        ev = self.bus.publish(event)
        self.captured.append(ev)
        if self._observer is not None:
            self._observer(ev)

    def reset_cell(self, scenario: str, seed: int) -> Cell:
        sc = self.scenarios.load(scenario)  # UnknownName / ScenarioError before anything changes
        cell = Cell(sc, seed, sink=self._sink, pacer=self.pacer)
        cell.max_motion_s = self.max_motion_s
        self.cell, self.scenario_name = cell, scenario
        self.on_reset(cell)
        return cell

    def snapshot(self) -> dict[str, Any]:
        """The whole state, read between motions (waits for the lock)."""
        with self.lock:
            return jsonable(self.cell.snapshot())

    def precheck_insert(self, hole: int, idle: bool) -> None:
        """Refuse an insertion job at the door (404/409) when it could not start;
        what a job ahead of it may change is checked only when the cell is idle."""
        self.cell.hole_index(hole)  # 404 before 409
        if self.estop_engaged:
            raise EstopEngaged("insert: the e-stop is engaged; release it (POST /api/estop/release) first")
        self.cell.check_insert(hole, now=idle)  # the cell's own interlocks, one place

    def check_jog(self, params: dict) -> dict:
        """Would this jog be allowed, against the cell as it stands (`Cell.check_jog`)?
        An engaged e-stop refuses it too; CellBusy while a command runs (the lock is let
        go while a paced motion waits: a command running is what says busy)."""
        if self.current is None and self.lock.acquire(timeout=0.25):
            try:
                out = self.cell.check_jog(**params) if self.current is None else None
            finally:
                self.lock.release()
            if out is not None:
                if self.estop_engaged and out["allowed"]:
                    out = {**out, "allowed": False,
                           "reason": "the e-stop is engaged: every motion is refused until it is released"}
                return out
        raise CellBusy("the cell is running a command: a jog can be checked once it has stopped")

    def where(self) -> str:
        """Where each module stands and what the gripper holds, in words (for a stop's message)."""
        c = self.cell
        parts = []
        for name in ("gripper", "sniffer"):
            r = c.state.r[0, c.module_index(name)]
            parts.append(f"{name} at ({r[0]:.3f}, {r[1]:.3f}, {r[2]:.3f}) mm")
        held = HELD_NAMES[int(c.state.gripped[0])]
        return ", ".join(parts) + (f", holding a {held}" if held != "none" else "")

    # ---- e-stop --------------------------------------------------------------
    @property
    def estop_engaged(self) -> bool:
        return self._estop.is_set()

    def engage_estop(self) -> None:
        self._estop.set()
        self.pacer.stop("e-stop")
        self.cell.note_stop()

    def release_estop(self) -> None:
        self._estop.clear()

    def stop_current(self) -> None:
        """Stop the running command as an e-stop would, without latching the e-stop."""
        self.pacer.stop("cancelled")

    # ---- commands ------------------------------------------------------------
    def execute(self, name: str, params: dict[str, Any], caller: dict[str, Any], job_id: str | None = None,
                observer: Callable[[dict], None] | None = None,
                cancelled: threading.Event | None = None) -> dict[str, Any]:
        cmd = COMMANDS.get(name)
        if cmd is None:
            raise UnknownName("command", name, list(COMMANDS))
        cid = next(self._ids)
        params = jsonable(params)
        base = {"command_id": cid, "command": name, "job_id": job_id}
        with self.lock:
            self.bus.publish({"type": "command", "t_s": self.cell.t_s, **base, "params": params,
                              "caller": caller})
            self.current = {"command": name, "command_id": cid, "job_id": job_id}
            self.captured, self._observer = [], observer
            try:
                result = self._run(cmd, params, cancelled)
            except BaseException as err:
                self.bus.publish({"type": "error", "t_s": self.cell.t_s, **base, "problem": problem_for(err)})
                raise
            finally:
                self.current, self._observer = None, None
                self.cell.settle_stop()
            self.bus.publish({"type": "command_result", "t_s": self.cell.t_s, **base, "result": result})
            return result

    def _run(self, cmd, params: dict, cancelled: threading.Event | None) -> dict:
        if cmd.moves and self.estop_engaged:
            raise EstopEngaged(f"{cmd.name}: the e-stop is engaged ({self.where()}); release it "
                               "(POST /api/estop/release) before moving the cell, then POST /api/cell/recover "
                               "to clear a cycle it stopped")
        self.pacer.begin(self.cell.t_s, hold=self._estop)  # (an e-stop landing now is kept, not wiped)
        if cancelled is not None and cancelled.is_set():
            raise Cancelled(f"{cmd.name}: cancelled before it started")
        cell = self.cell
        cp = cell.checkpoint() if cmd.moves else None
        try:
            return jsonable(cmd.run(self, **params))
        except (Interrupted, EstopEngaged) as stop:
            raise self._stopped(cmd.name, stop) from None
        except (TwinError, ValueError):
            raise
        except Exception as err:
            incident = f"{cmd.name}-{id(err):x}"
            log.exception("unexpected fault in command %s (incident %s); rolling the cell back", cmd.name,
                          incident)
            if cp is not None and self.cell is cell:
                cell.restore(cp)
                self.bus.publish({"type": "rollback", "t_s": cell.t_s, "command": cmd.name, "incident": incident})
                self.on_restore(cell)
            raise InternalFault(f"{cmd.name}: an unexpected fault (logged as incident {incident}); "
                                "the cell was rolled back to its state before the command") from None

    def _stopped(self, name: str, stop: Exception) -> TwinError:
        where = str(stop)
        if isinstance(stop, Interrupted):
            where = f"stopped at t = {stop.t_s:.3f} s"
        elif where.startswith("e-stop: "):
            where = where[len("e-stop: "):]
        if self.estop_engaged or self.pacer.reason != "cancelled":
            return EstopEngaged(f"{name}: e-stop: {where}; {self.where()}; motion is refused until POST "
                                "/api/estop/release (then POST /api/cell/recover clears what it left mid-cycle)")
        return Cancelled(f"{name}: cancelled while running: {where}")
