"""Listing recorded sessions: 10,000 small recordings in a throw-away folder,
listed through the sessions index (`server.sessions.index`) as GET
/api/sessions lists them: once to build the index (every file read), then
again from a fresh index object (a restarted server: the index on disk, no
file read). Prints both times; the target for the second is under 200 ms.

    .venv/bin/python benchmarks/list_sessions.py           # 10,000 recordings
    .venv/bin/python benchmarks/list_sessions.py -n 2000
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from server.sessions.format import RecordingWriter, SessionStore, make_header  # noqa: E402
from server.sessions.index import SessionIndex  # noqa: E402
from twin.scenario import Scenario  # noqa: E402

TARGET_MS = 200.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=10_000, help="recordings (default 10000; at most 50000)")
    args = ap.parse_args()
    n = max(10, min(args.n, 50_000))
    header = make_header(Scenario(), 0, "bench", "bench")
    with tempfile.TemporaryDirectory(prefix="workcell-bench-") as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        for i in range(n):
            w = RecordingWriter(folder / f"20260101-{i // 1000:06d}.{i % 1000:03d}-bench0.jsonl", header)
            w.append({"type": "reset", "t_s": 0.0, "scenario": "bench", "seed": i, "seq": 1})
            w.close("bench")
        made = time.perf_counter() - t0
        t0 = time.perf_counter()
        first = SessionIndex(SessionStore(folder))
        listed = first.summaries()
        build = (time.perf_counter() - t0) * 1e3
        t0 = time.perf_counter()
        again = SessionIndex(SessionStore(folder))
        relisted = again.summaries()
        warm = (time.perf_counter() - t0) * 1e3
        t0 = time.perf_counter()
        again.summaries()
        hot = (time.perf_counter() - t0) * 1e3
    assert len(listed) == len(relisted) == n and again.reads == 0
    print(f"{n} recordings (written in {made:.1f} s)")
    print(f"first listing, building the index ({first.reads} files read): {build:8.1f} ms")
    print(f"listing after a restart (index from disk, {again.reads} files read): {warm:8.1f} ms")
    print(f"listing again in the same process:                 {hot:8.1f} ms")
    print(f"target: after a restart under {TARGET_MS:.0f} ms: {'met' if warm < TARGET_MS else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
