"""The viewer's clock and timelines: what the event stream says about where each
module is at any simulated time, and which simulated time to show now.

No viser here. `server.view` feeds events in arrival order and asks, once per
frame, for the time to show and each module's reported position at that time.

Pacing. The cell's pacer blocks after emitting each movement (a `motion`, a
`dwell`, the spiral's `path`) until that movement's end has been shown in wall
time, and emits nothing while it blocks. So when an event arrives, every
movement received before it has been shown to its end: that end is a *floor*
for the simulated time to show. Between arrivals the shown time advances at
the pace (simulated seconds per wall second), never past the *horizon* (the
latest time any received event describes). The pace is given (the server's
`time_scale`) or estimated from arrivals: consecutive arrivals are separated by
at least the paced wall time of the floor's advance, so the largest recent
ratio is the pace; a burst (instant mode) gives an infinite pace and the view
shows end states.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from twin.motion import position_at_event

INSTANT = float("inf")
#: a floor advance shorter than this (s) says too little about the pace
_MIN_SAMPLE_S = 0.02
#: arrivals closer than this (wall s) with a real floor advance: a burst
_BURST_WALL_S = 1e-3


@dataclass
class Movement:
    """One timed movement of a module, in reported coordinates (mm)."""

    t0: float
    t1: float
    start: np.ndarray  # (3,)
    event: dict | None = None  # a `motion` event (position_at_event animates it)
    times: np.ndarray | None = None  # a `path`: vertex times (N,) ...
    points: np.ndarray | None = None  # ... and vertices (N, 3)

    def at(self, t: float) -> np.ndarray:
        t = min(max(t, self.t0), self.t1)
        if self.event is not None:
            return np.asarray(position_at_event(self.event, t), dtype=float)
        if self.points is not None:
            return np.array([np.interp(t, self.times, self.points[:, k]) for k in range(3)])
        return self.start

    @property
    def end(self) -> np.ndarray:
        return self.at(self.t1)

    def vertices(self, ta: float, tb: float) -> list[tuple[float, np.ndarray]]:
        """Corners of the path strictly inside (ta, tb] (a straight motion has none
        but its end), for drawing trails without sampling."""
        out = []
        if self.points is not None:
            for t, p in zip(self.times, self.points):
                if ta < t <= tb and t <= self.t1:
                    out.append((float(t), p))
        if ta < self.t1 <= tb:
            out.append((self.t1, self.end))
        return out

    def truncate(self, t: float) -> None:
        self.t1 = max(self.t0, min(self.t1, t))


def movement_from(event: dict, here: np.ndarray) -> Movement | None:
    """The movement an event describes, if any (`here`: the module's position)."""
    kind = event.get("type")
    t0 = float(event.get("t_s", 0.0))
    if kind == "motion":
        start = np.asarray(event["from_mm"], dtype=float)
        return Movement(t0, t0 + float(event["duration_s"]), start, event=event)
    if kind == "path":
        pts = np.asarray(event["points_mm"], dtype=float)
        times = np.asarray(event["times_s"], dtype=float)
        if len(pts) == 0:
            return None
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.full(len(pts), here[2])])
        return Movement(float(times[0]), float(times[-1]), pts[0], times=times, points=pts)
    if kind == "dwell":
        return Movement(t0, t0 + float(event.get("duration_s", 0.0)), here.copy())
    return None


@dataclass
class Track:
    """One module's movements, in its own (monotonic) simulated time."""

    home: np.ndarray  # (3,) reported position before the first movement
    moves: list[Movement] = field(default_factory=list)

    def add(self, mv: Movement) -> None:
        if self.moves and mv.t0 < self.moves[-1].t0:  # out of order: keep the list sorted
            i = bisect.bisect_right([m.t0 for m in self.moves], mv.t0)
            self.moves.insert(i, mv)
        else:
            self.moves.append(mv)

    def last_position(self) -> np.ndarray:
        return self.moves[-1].end if self.moves else self.home

    def current(self, t: float) -> Movement | None:
        i = bisect.bisect_right([m.t0 for m in self.moves], t) - 1
        return self.moves[i] if i >= 0 else None

    def at(self, t: float) -> np.ndarray:
        mv = self.current(t)
        return self.home if mv is None else mv.at(t)

    def moving(self, t: float) -> bool:
        mv = self.current(t)
        return mv is not None and t < mv.t1 and (mv.event is not None or mv.points is not None)

    def stop(self, t: float, at_mm) -> None:
        """An e-stop landed at t: the running movement ends there, nothing after it runs."""
        self.moves = [m for m in self.moves if m.t0 <= t]
        if self.moves:
            self.moves[-1].truncate(t)
            if at_mm is not None and self.moves[-1].event is not None:
                ev = dict(self.moves[-1].event)
                ev["to_mm"] = list(at_mm)
                self.moves[-1].event = ev

    def prune(self, t: float, keep: int = 4) -> None:
        """Forget movements that ended before t (keeping a few for trails)."""
        done = 0
        for m in self.moves:
            if m.t1 < t:
                done += 1
            else:
                break
        drop = max(0, done - keep)
        if drop:
            self.home = self.moves[drop - 1].end
            del self.moves[:drop]

    @property
    def end_time(self) -> float:
        return max((m.t1 for m in self.moves), default=0.0)


class SimClock:
    """Which simulated time to show at a wall time (see the module docstring)."""

    def __init__(self, pace: float | None = None, window: int = 6):
        self.fixed = pace  # simulated s per wall s, INSTANT, or None (estimate)
        self.t = 0.0  # the time shown
        self.floor = 0.0
        self.horizon = 0.0
        self._samples: deque[float] = deque(maxlen=window)
        self._last: tuple[float, float] | None = None  # (wall, floor) at the previous arrival
        self._anchor = (0.0, 0.0)  # (wall, t) the shown time advances from

    @property
    def pace(self) -> float:
        if self.fixed is not None:
            return self.fixed
        return max(self._samples) if self._samples else 1.0

    @property
    def instant(self) -> bool:
        return self.pace == INSTANT

    def reset(self, wall: float) -> None:
        self.t = self.floor = self.horizon = 0.0
        self._last = (wall, 0.0)
        self._anchor = (wall, 0.0)

    def arrive(self, wall: float, floor: float, horizon: float) -> None:
        """An event arrived at `wall`; all movements before it end by `floor`."""
        if self._last is not None:
            w_prev, f_prev = self._last
            df, dw = floor - f_prev, wall - w_prev
            if df > _MIN_SAMPLE_S:
                self._samples.append(INSTANT if dw < _BURST_WALL_S else df / dw)
        self._last = (wall, max(floor, self._last[1] if self._last else floor))
        self.floor = max(self.floor, floor)
        self.horizon = max(self.horizon, horizon, self.floor)
        self.t = max(self.t, self.floor)
        self._anchor = (wall, self.t)

    def stopped(self, wall: float, t_stop: float, horizon: float) -> None:
        """An e-stop landed at t_stop: nothing after it happened."""
        self.horizon = horizon
        self.floor = min(self.floor, t_stop) if self.floor > t_stop else self.floor
        self.t = min(self.t, max(t_stop, self.floor))
        self._anchor = (wall, self.t)
        self._last = (wall, self.floor)

    def now(self, wall: float) -> float:
        pace = self.pace
        if pace == INSTANT:
            self.t = self.horizon
        else:
            w0, t0 = self._anchor
            self.t = min(self.horizon, max(self.t, t0 + (wall - w0) * pace))
        return self.t
