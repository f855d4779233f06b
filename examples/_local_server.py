"""The examples' local server: `workcell serve` in a subprocess on a free loopback
port, for the length of a `with` block, and the JSON-or-problem check of an
answer. Not an example itself (examples/NN_*.py are); 03 and 04 import it."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx


def workcell() -> list[str]:
    """This Python's `workcell` command: its console script, else `python -m workcell`."""
    exe = Path(sys.executable).parent / "workcell"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "workcell"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """`workcell serve` in a subprocess, for the length of a `with` block."""

    def __init__(self, folder: Path, seed: int = 0, time_scale: str = "instant"):
        self.folder, self.port = folder, free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.cmd = [*workcell(), "serve", "--port", str(self.port), "--no-viewer", "--seed", str(seed),
                    "--time-scale", time_scale, "--data-dir", str(folder / "data"), "--log-level", "warning"]
        self.log_path = folder / "server.log"
        self.proc: subprocess.Popen | None = None
        self.returncode: int | None = None

    def __enter__(self) -> Server:
        with self.log_path.open("wb") as log:
            self.proc = subprocess.Popen(self.cmd, stdout=log, stderr=subprocess.STDOUT, cwd=self.folder)
        deadline = time.monotonic() + 20
        while True:
            if self.proc.poll() is not None:
                sys.exit(f"the server exited with status {self.proc.returncode}:\n{self.log_path.read_text()}")
            try:
                if httpx.get(f"{self.url}/api/health", timeout=1).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                self.stop()
                sys.exit(f"the server did not answer /api/health in 20 s:\n{self.log_path.read_text()}")
            time.sleep(0.1)

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> int | None:
        """SIGINT (a graceful shutdown, exit status 0); terminate, then kill, if it hangs."""
        p = self.proc
        if p is not None and p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.terminate()
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        self.returncode = None if p is None else p.returncode
        return self.returncode


def check(r: httpx.Response) -> dict:
    """The JSON body of a successful response; a problem body's title and detail otherwise."""
    if r.is_error:
        problem = r.json() if r.headers.get("content-type", "").endswith("json") else {}
        sys.exit(f"{r.request.method} {r.request.url.path}: {r.status_code} {problem.get('title', r.reason_phrase)}: "
                 f"{problem.get('detail', r.text)}")
    return r.json()
