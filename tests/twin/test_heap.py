"""twin.heap: after keep_freed_memory(), a campaign's temporaries reuse freed pages
instead of faulting fresh ones in (glibc only). The same rounds in a process
without it fault ~10,000 pages in (its note in twin/heap.py)."""

from __future__ import annotations

import platform
import resource

import numpy as np
import pytest

from twin.heap import keep_freed_memory

pytestmark = pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
                                reason="glibc's malloc only")


def faults_of(fn) -> int:
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    fn()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


def test_freed_blocks_are_reused_not_faulted_in_afresh():
    assert keep_freed_memory() is True
    assert keep_freed_memory() is True  # once per process; asking again is harmless

    def temporaries():  # a motion's worth of 1 MB temporaries, alive together, then all freed
        keep = []
        for _ in range(20):
            a = np.empty(1 << 17)
            a[:] = 1.0
            keep.append(a)
        del keep

    temporaries()  # the heap grows to hold them
    pages = (20 << 20) // resource.getpagesize()
    # glibc's defaults trim the freed 20 MB off the heap's top, so each round faults ~5,000
    # pages in again (10,195 for two rounds, measured in a process without the setting)
    assert faults_of(lambda: (temporaries(), temporaries())) < pages // 10
