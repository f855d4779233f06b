"""The server the benchmarks measure: `python -m server` from a checkout, in its own
process on a free loopback port (instant time, no viewer, a throw-away data
folder), and its resident memory."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def start_server(root: Path, data_dir: str) -> tuple[subprocess.Popen, str, list[str]]:
    """`python -m server` from `root`; the process, the API's base URL and its output (read on in a thread)."""
    env = {**os.environ, "PYTHONPATH": str(root), "WORKCELL_DATA_DIR": data_dir}
    env.pop("WORKCELL_TOKEN", None)
    proc = subprocess.Popen([sys.executable, "-m", "server", "--port", "0", "--no-viewer", "--time-scale", "instant",
                             "--log-level", "warning"], cwd=root, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"console and API at (http://\S+?)/ ", line)
        if m:
            threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()  # never a full pipe
            return proc, m.group(1), lines
    proc.kill()
    raise SystemExit("the server did not start:\n" + "".join(lines))


def stop_server(proc: subprocess.Popen) -> None:
    """SIGTERM, as an operator's Ctrl-C; killed after 15 s."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()


def rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")
