"""How late the event loop runs: a task that sleeps `INTERVAL_S` and measures how
much later than that it woke. The worst lag of each wall-clock minute is kept
for the last `MINUTES` (GET /api/health's `loop_lag`): a route that computes or
serializes on the loop shows there as the time it held every other request,
the main API's e-stop among them."""

from __future__ import annotations

import asyncio
import time
from collections import deque
from datetime import UTC, datetime
from typing import Any

INTERVAL_S = 0.05
MINUTES = 60


class LoopLag:
    def __init__(self, interval_s: float = INTERVAL_S, minutes: int = MINUTES):
        self.interval_s = interval_s
        self._minutes: deque[tuple[int, float]] = deque(maxlen=minutes)  # (minute since the epoch, worst s)
        self._task: asyncio.Task | None = None

    def record(self, lag_s: float, now: float | None = None) -> None:
        minute = int((time.time() if now is None else now) // 60)
        if self._minutes and self._minutes[-1][0] == minute:
            if lag_s > self._minutes[-1][1]:
                self._minutes[-1] = (minute, lag_s)
        else:
            self._minutes.append((minute, lag_s))

    async def _run(self) -> None:
        while True:
            t0 = time.monotonic()
            await asyncio.sleep(self.interval_s)
            self.record(max(0.0, time.monotonic() - t0 - self.interval_s))

    def start(self) -> LoopLag:
        self._task = asyncio.get_running_loop().create_task(self._run(), name="workcell-loop-lag")
        return self

    def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()

    def report(self) -> dict[str, Any]:
        """The worst lag (ms) of this minute, of the last hour, and of each minute."""
        per = [{"minute": datetime.fromtimestamp(m * 60, UTC).isoformat(timespec="minutes"),
                "worst_ms": round(lag * 1e3, 3)} for m, lag in self._minutes]
        return {"interval_ms": self.interval_s * 1e3,
                "worst_this_minute_ms": per[-1]["worst_ms"] if per else 0.0,
                "worst_ms": max((p["worst_ms"] for p in per), default=0.0), "per_minute": per}
