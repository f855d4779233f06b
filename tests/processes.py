"""A process's descendants, and whether one is still alive, read from /proc
(Linux): for the tests that a command or a server leaves no worker behind."""

from __future__ import annotations

import contextlib
import os
import signal
import time
from pathlib import Path


def descendants(pid: int) -> set[int]:
    """Every descendant of pid."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = {c for c, pp in parent.items() if pp == p}
        out |= kids
        todo.extend(kids)
    return out


def alive(pid: int) -> bool:
    """Whether pid runs (neither gone nor a zombie)."""
    try:
        return (Path(f"/proc/{pid}") / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def outlived(pids: set[int], within_s: float = 10.0) -> set[int]:
    """Those of pids still alive after waiting up to within_s for them all to end."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline and any(alive(p) for p in pids):
        time.sleep(0.1)
    return {p for p in pids if alive(p)}


def kill_left(pids: set[int], marker: bytes) -> None:
    """SIGKILL to those of pids still alive whose command line holds marker (a
    failed test's leftovers; the marker guards against a pid reused meanwhile)."""
    for p in pids:
        with contextlib.suppress(OSError):
            if alive(p) and marker in (Path(f"/proc/{p}") / "cmdline").read_bytes():
                os.kill(p, signal.SIGKILL)
