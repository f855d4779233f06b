"""Keep the C heap's freed memory for reuse, in a process that runs campaigns.

A campaign chunk makes thousands of numpy temporaries of its 8,000 trials
(64 KB to a few MB each). glibc's malloc maps a block over its mmap threshold
afresh (the threshold adapts up to the largest block freed so far), and gives
the heap's top back to the kernel once more than its trim threshold (twice
that) is free there: a motion's temporaries, freed together, go back, and the
next motion's fault their pages in afresh, about 1 ns an element on this
project's machines, a fifth of a fresh-cell trial's time. Raising the mmap
threshold to 32 MB and the trim threshold to 1 GB keeps those pages in the
heap, where the next temporaries reuse them: the heap stays at the process's
peak (about 200 MB for a chunk) instead of shrinking between motions. Results
are not touched: only where the bytes live.

`keep_freed_memory()` sets this once per process (glibc's mallopt; on another
C library it does nothing and says so by returning False), and only where the
process is there to run chunks: the process pool's workers (`twin.pool`) and a
campaign run in the caller's own process (`run_campaigns` with `run_here`:
`workcell run` and `sweep`, the benchmarks). Not in the server's process,
which runs no trial, and not on dask's workers, whose memory dask manages
itself (it sets MALLOC_TRIM_THRESHOLD_ low on purpose, to give memory back).
It is process-wide and stays: call it only in a process of that kind.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from functools import cache

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h
#: blocks above this are still mapped afresh (glibc's largest dynamic threshold on 64-bit)
MMAP_THRESHOLD = 32 * 1024 * 1024
#: free memory at the heap's top kept before it is given back
TRIM_THRESHOLD = 1024 * 1024 * 1024


@cache
def keep_freed_memory() -> bool:
    """Tell glibc's malloc to keep freed blocks for reuse (see the module's note);
    True if it took both settings."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) & bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
