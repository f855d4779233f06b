"""A real server (`python -m server`) in its own process on a free loopback
port: `start` it, `stop` it with SIGTERM as an operator's Ctrl-C would."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def start(tmp_path: Path, *args: str) -> tuple[subprocess.Popen, str, list[str]]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "WORKCELL_DATA_DIR": str(tmp_path)}
    env.pop("WORKCELL_TOKEN", None)
    proc = subprocess.Popen([sys.executable, "-m", "server", "--port", "0", "--no-viewer", "--seed", "7",
                             "--log-level", "warning", *args],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 20:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"console and API at (http://\S+?)/ ", line)
        if m:
            proc.drain = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
            proc.drain.start()
            return proc, m.group(1), lines
    proc.kill()
    proc.wait()
    proc.stdout.close()
    raise AssertionError("the server did not start:\n" + "".join(lines))


def stop(proc: subprocess.Popen, timeout_s: float = 8.0) -> int:
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise AssertionError("the server did not shut down in time") from None
    finally:
        proc.drain.join(5)
        proc.stdout.close()
