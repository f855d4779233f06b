"""Building a big, long-lived thing without the cyclic collector stopping the server.

A checked sweep grid is some 670,000 tracked objects (a validated scenario per
point). Built with the collector on, it sets off full passes that walk
everything alive, every thread stopped meanwhile, the stop line's included:
176-498 ms each, measured, growing with every grid alive; and each later full
pass walks it again. `long_lived()` builds with the collector paused and then
freezes what was built (`gc.freeze`: the permanent generation, which no pass
walks; `server.main` freezes the imports the same way at start). Measured on a
10,000-point grid: the worst stall of another thread 6-7 ms, and the build
itself 1.0 s in place of 1.7-2.4 s.

What it costs: freezing takes everything alive at that moment, not the grid
alone. What refcounting frees is freed as before (the grid, once its job ends:
pydantic models hold no cycles); an object already alive then that later dies
in a reference cycle is never collected: a few kB a sweep, not a growth with
the sweep's size."""

from __future__ import annotations

import gc
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_lock = threading.Lock()
_building = 0
_was_enabled = True


@contextmanager
def long_lived() -> Iterator[None]:
    """Build inside: no cyclic collection meanwhile (in any thread), and what is alive at the end frozen."""
    global _building, _was_enabled
    with _lock:
        if _building == 0:
            _was_enabled = gc.isenabled()
            gc.disable()
        _building += 1
    try:
        yield
    finally:
        with _lock:
            _building -= 1
            if _building == 0:
                gc.freeze()
                if _was_enabled:
                    gc.enable()
