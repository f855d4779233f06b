"""The numbered scripts in examples/ run, exit 0 and print what they promise, so
they never rot. Each runs in a subprocess with this Python, from an empty folder
and with its own temporary folder, both of which must be empty afterwards (the
examples write only to temporary folders, and clean them up). The server
examples start `workcell serve` themselves: the console script beside this
Python is first on their PATH."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("[0-9][0-9]_*.py"))

#: text each example's stdout must contain
EXPECT = {
    "01_one_cell.py": ["cell: paper-1993, seed 7", "beam calibration", "hole 1: inserted", "sniffer", "peg",
                       "cycle "],
    "02_campaign.py": ["campaign paper-1993: 300 trials per row", "25 um, no chamfer", "26 um, chamfer",
                       "failed trials by reason", "clearance sweep", "95% interval"],
    "03_http_client.py": ["POST /api/calibration/beams", "202 Accepted", "succeeded", "hole 1: inserted",
                          "409 (application/problem+json)", "already filled", "exit status 0"],
    "04_export_mcap.py": ["session ", "exit status 0", "$ workcell export", "metadata workcell.recording",
                          "/scene", "/tf", "/workcell/events", "foxglove.SceneUpdate", "insertion_result"],
}


def test_examples_are_there():
    assert [p.name for p in EXAMPLES] == sorted(EXPECT), "give every example its expected text in EXPECT"


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.stem)
def test_example_has_a_docstring_and_main(script: Path):
    text = script.read_text(encoding="utf-8")
    tree = ast.parse(text)
    doc = ast.get_docstring(tree)
    assert doc, f"{script.name} has no docstring"
    assert f".venv/bin/python examples/{script.name}" in doc, "the docstring says how to run it"
    assert any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body)
    assert 'if __name__ == "__main__":\n    main()' in text
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not {m for m in imported if m == "server" or m.startswith("server.")}, \
        "examples drive the server over HTTP and the command line only"


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.stem)
def test_example_runs(script: Path, tmp_path: Path):
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    bin_dir = str(Path(sys.executable).parent)
    env = {**os.environ, "TMPDIR": str(tmp), "PATH": bin_dir + os.pathsep + os.environ.get("PATH", "")}
    env.pop("WORKCELL_DATA_DIR", None)
    proc = subprocess.run([sys.executable, "-W", "error", str(script)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, f"exit status {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    for text in EXPECT[script.name]:
        assert text in proc.stdout, f"{text!r} not in the output:\n{proc.stdout}"
    assert not list(cwd.iterdir()), "an example wrote into the current folder"
    assert not list(tmp.iterdir()), "an example left its temporary folder behind"
