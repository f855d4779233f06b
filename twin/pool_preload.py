"""Imported once by the pool's fork server (`twin.pool`: a process running
threads, the server, forks its campaign workers from that server): the twin's
modules imported and its compiled kernels loaded (`twin.warm`), so that every
worker forked from it starts at once, warm.

A failure here only leaves the workers cold: it is said on stderr, and each
worker then loads what it needs at its first chunk, where an error reaches the
campaign as that chunk's error. multiprocessing's fork server would otherwise
die of it, and with it every pool.
"""

from __future__ import annotations

import sys

try:
    from .warm import warm

    warm()
except Exception as err:  # noqa: BLE001 (see above: the chunk itself reports it)
    sys.stderr.write(f"twin.pool_preload: the kernels were not loaded ({err!r}); each campaign worker "
                     "loads them at its first chunk\n")
