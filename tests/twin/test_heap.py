"""twin.heap: after keep_freed_memory(), a campaign's temporaries reuse freed pages
instead of faulting fresh ones in (glibc only), measured in fresh processes (a
process that has freed a large block already has glibc's thresholds raised);
and a campaign sets it only in a process that runs chunks."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

from twin import campaign
from twin.scenario import Scenario

ROUNDS = """
import resource, sys
import numpy as np
if sys.argv[1] == "kept":
    from twin.heap import keep_freed_memory
    assert keep_freed_memory() and keep_freed_memory()  # once per process; asking again is harmless
def temporaries():  # a motion's worth of 1 MB temporaries, alive together, then all freed
    keep = []
    for _ in range(20):
        a = np.empty(1 << 17)
        a[:] = 1.0
        keep.append(a)
    del keep
temporaries()  # the heap grows to hold them
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
temporaries(), temporaries()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", ROUNDS, mode], capture_output=True, text=True, check=True)
    return int(out.stdout)


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's malloc only")
def test_freed_blocks_are_reused_not_faulted_in_afresh():
    pages = (40 << 20) // 4096  # two rounds of 20 MB
    assert faults("default") > pages // 2  # glibc trims the freed 20 MB off the heap's top each round
    assert faults("kept") < pages // 20


@pytest.mark.parametrize("run_here, executor, sets", [(True, "process", True), (False, "process", False),
                                                      (True, "dask", False)])
def test_only_a_process_that_runs_chunks_keeps_its_heap(monkeypatch, run_here, executor, sets):
    calls = []
    monkeypatch.setattr(campaign, "keep_freed_memory", lambda: calls.append(1))
    monkeypatch.setattr(campaign, "run_chunks", lambda *a, **k: [])  # (nothing is run: only who asks)
    monkeypatch.setattr(campaign, "run_row", lambda *a, **k: {})
    campaign.run_campaigns([Scenario()], 10, 1, executor=executor, run_here=run_here)
    assert bool(calls) is sets
