"""Imported once by the pool's fork server (`twin.pool`: a process running
threads, the server, forks its campaign workers from that server): the twin's
modules imported and its compiled kernels loaded (`twin.warm`), so that every
worker forked from it starts at once, warm.

A failure here only leaves the workers cold: each then loads what it needs at
its first chunk, and an error there reaches the campaign as that chunk's error.
multiprocessing's fork server would otherwise die of it, and with it every pool.
"""

from __future__ import annotations

try:
    from .warm import warm

    warm()
except Exception:  # noqa: BLE001 (see above: the chunk itself reports it)
    pass
