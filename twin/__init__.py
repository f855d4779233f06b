"""Workcell Twin core: the simulated precision assembly cell and the
self-calibrating peg-in-hole strategy of Paulos & Canny.

Units in the core: millimetres, seconds, radians, throughout. Reports and
displays convert to micrometres (errors) and degrees (angles).

Pure numpy: nothing in this package imports a web framework.
"""

__version__ = "0.1.0"

from .kernel_cache import drop_stale as _drop_stale

_drop_stale()  # before any kernel runs: cached kernels built on older helpers are compiled afresh
