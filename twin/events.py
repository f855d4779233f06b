"""The one stream of events. The executor and the strategy emit plain dicts to
a sink; the server's event bus, the viewer and the recorder consume the same
dicts. Events are only built for a batch of one (the interactive cell): a
campaign passes no sink and pays nothing.

Every event has `type` and `t_s` (simulated time). Positions are mm, errors
um, angles deg, each field named with its unit."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

Event = dict[str, Any]
Sink = Callable[[Event], None]


class Pacer(Protocol):
    """Paces simulated time against the wall clock for a watching operator.
    `until(t_s)` returns once simulated time t_s has been shown, or raises
    `Interrupted` with the simulated time at which an e-stop landed."""

    def until(self, t_s: float) -> None: ...


class Interrupted(Exception):
    def __init__(self, t_s: float):
        super().__init__(f"interrupted at t = {t_s:.3f} s")
        self.t_s = t_s


def mm(v) -> list[float]:
    return [round(float(x), 6) for x in np.ravel(v)]


def um(v) -> float | list[float]:
    a = np.asarray(v, dtype=float) * 1e3
    return round(float(a), 4) if a.ndim == 0 else [round(float(x), 4) for x in a.ravel()]


def scalar(v) -> float:
    return float(np.ravel(v)[0])
