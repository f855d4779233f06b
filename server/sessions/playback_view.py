"""A recording shown in a 3D view of its own: a second `server.view.CellView`
(its own viser server), fed the recorded events, never the live cell.

The view is built from a fresh `twin.cell.Cell` with the recorded scenario and
seed (the same hidden truth as the recorded session, at its start) and then
only fed events through `CellView.handle`, as the live view is fed by the bus.
Its clock is replaced by a `PlayheadClock`, so the time it shows is the
playhead. Going back in time rebuilds the view and feeds it again from the
start (a view only moves forward); going forward feeds what is due.

The stream carries all the view needs (the grasp offset comes in `grasp`
events); recordings of format 1 are upgraded as they are read
(`twin.recording.upgrade`).
"""

from __future__ import annotations

import logging

import numpy as np

from server.sessions.format import RECORDER_TYPES, scenario_of
from server.sessions.playstate import Timeline
from server.view.timeline import INSTANT, SimClock
from twin.cell import Cell

log = logging.getLogger("workcell.playback")
#: a playhead move longer than this (s, simulated) is a jump: end states, no beam-break hold
JUMP_S = 0.5


class PlayheadClock(SimClock):
    """The viewer's clock, pinned to the playhead (the view never runs ahead)."""

    def __init__(self, pace: float = 1.0):
        super().__init__(pace)
        self.playhead = 0.0

    def now(self, wall: float) -> float:
        self.t = self.playhead
        return self.t


class PlaybackScene:
    def __init__(self, timeline: Timeline, host: str = "127.0.0.1", port: int = 0, speed: float = 1.0,
                 door=None):
        """`door`: who may connect to its viewer (a `server.view.door.ViewerDoor`; None: its default)."""
        self.tl = timeline
        self.door = door
        self.scenario = scenario_of(timeline.rec.header)
        self.host, self.port = host, port
        self.speed = speed
        self.view = None
        self.cell: Cell | None = None
        self.fed = 0
        self.shown = 0.0

    @property
    def url(self) -> str | None:
        return None if self.view is None else self.view.url

    def _fresh(self) -> Cell:
        return Cell(self.scenario, self.tl.rec.seed)

    def rebuild(self) -> None:
        """Back to the recording's start (a new build of the scene)."""
        self.cell = self._fresh()
        if self.view is None:
            from server.view.live import CellView  # viser only when a playback is shown

            self.view = CellView(self.cell, self.host, self.port, animate=False, time_scale=self.speed,
                                 door=self.door)
            self.view.clock = PlayheadClock(self.speed)
            self.view.server.gui.add_markdown(f"**Playback** of session `{self.tl.rec.id}` "
                                              f"(scenario {self.tl.rec.scenario_name}, seed {self.tl.rec.seed})")
        else:
            self.view.clock.playhead = 0.0  # (set_cell draws a frame: at the start, not the old playhead,
            self.view.set_cell(self.cell)   # or the trails would begin where the playhead was)
        self.fed = 0
        self.shown = 0.0

    def set_speed(self, speed: float) -> None:
        self.speed = speed
        if self.view is not None:
            self.view.clock.fixed = speed

    def show(self, t: float, jump: bool | None = None) -> None:
        """Draw the recording at playhead t (simulated s)."""
        if self.view is None or t < self.shown - 1e-9:
            self.rebuild()
        jump = (abs(t - self.shown) > JUMP_S) if jump is None else jump
        tl = self.tl
        while self.fed < len(tl.events) and tl.keys[self.fed] <= t + 1e-9:
            ev = tl.events[self.fed]
            self.fed += 1
            if ev.get("type") not in RECORDER_TYPES:
                self.view.handle(ev)
        clock = self.view.clock
        clock.playhead = t
        clock.fixed = INSTANT if jump else self.speed
        try:
            self.view.step()
        finally:
            clock.fixed = self.speed
        self.shown = t

    # ---- what is shown (tests, the API) -------------------------------------------------------------
    def module_position_mm(self, module: str) -> np.ndarray:
        return self.view.module_position_mm(module)

    def beam_colors(self) -> dict:
        return self.view.beam_colors()

    def close(self) -> None:
        if self.view is not None:
            try:
                self.view.close()
            except Exception:
                log.exception("closing the playback viewer failed")
            self.view = None
