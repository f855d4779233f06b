"""Pacing simulated time against the wall clock, and the stop that an e-stop
(or cancelling the running job) puts into a motion.

The executor calls `until(t_s)` at the end of each motion it commits; the pacer
sleeps until that much simulated time has been shown (`time_scale` simulated
seconds per wall second), or returns at once in instant mode. When a stop is
requested it raises `twin.events.Interrupted` with the simulated time at which
the stop landed; the executor truncates the motion there and raises
`EstopEngaged`. A stop lands within a millisecond or so: the sleep is a wait
on the stop event itself."""

from __future__ import annotations

import threading
import time

from twin.events import Interrupted


class WallPacer:
    def __init__(self, time_scale: float | None):
        """`time_scale` None: instant."""
        self.time_scale = time_scale
        self._stop = threading.Event()
        self._gate = threading.Lock()  # begin's look-and-clear and stop's set never interleave
        self._shown = 0.0
        self.reason: str | None = None

    @property
    def instant(self) -> bool:
        return self.time_scale is None

    def begin(self, t_s: float, hold: threading.Event | None = None) -> None:
        """A command starts at simulated time t_s (idle wall time is not caught up).
        A stop from before is cleared, unless `hold` (the e-stop's latch) is set:
        looking at it and clearing are one step against `stop`, so an e-stop that
        lands while a command begins is never wiped."""
        self._shown = float(t_s)
        with self._gate:
            if hold is None or not hold.is_set():
                self._stop.clear()
                self.reason = None

    def stop(self, reason: str) -> None:
        """Interrupt the running motion (and every later one until `begin`)."""
        with self._gate:
            self.reason = reason
            self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def until(self, t_s: float) -> None:
        start = self._shown
        if self._stop.is_set():
            raise Interrupted(min(start, t_s))
        if self.time_scale is None or t_s <= start:
            self._shown = max(start, t_s)
            return
        w0 = time.monotonic()
        wall = (t_s - start) / self.time_scale
        if self._stop.wait(wall):
            elapsed = time.monotonic() - w0
            raise Interrupted(min(t_s, start + elapsed * self.time_scale))
        self._shown = t_s
