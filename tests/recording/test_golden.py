"""The golden recordings (tests/golden/*.jsonl, made by tests/golden/make_golden.py)
verified with `workcell replay --verify`, run as a user runs it: they are
regression tests for the twin. If a change to the core alters what the cell does,
this fails naming the first event that differs; regenerate them deliberately
(see make_golden.py) and commit them with the change."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from server.sessions.format import RECORDER_TYPES, chained, read

from .conftest import GOLDEN, REPO

GOLDEN_FILES = sorted(GOLDEN.glob("*.jsonl"))


def workcell(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    e = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""), **(env or {}))
    return subprocess.run([sys.executable, "-m", "workcell", *args], capture_output=True, text=True, cwd="/",
                          env=e, timeout=300, check=False)


def test_there_are_golden_recordings():
    assert {p.stem for p in GOLDEN_FILES} >= {"calibrate-sniff", "insert", "estop", "cancel", "fig3"}


@pytest.mark.parametrize("path", GOLDEN_FILES, ids=lambda p: p.stem)
def test_golden_recording_verifies(path: Path):
    proc = workcell("replay", "--verify", str(path))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.startswith(f"verified {path}: all ") and "events match" in proc.stdout


def test_a_changed_event_is_a_mismatch_naming_the_first_one(tmp_path):
    lines = (GOLDEN / "insert.jsonl").read_text().splitlines()
    k = next(i for i, x in enumerate(lines) if "\"type\":\"estimate\"" in x and "\"what\":\"sniffer\"" in x)
    ev = json.loads(lines[k])
    ev["error_um"]["radial"] += 0.5  # as if the physics had changed
    lines[k] = json.dumps(ev, separators=(",", ":"))
    bad = tmp_path / "changed.jsonl"
    bad.write_text("".join(chained([json.loads(x) for x in lines])))  # as another twin would record it
    proc = workcell("replay", "--verify", str(bad))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    out = proc.stdout.splitlines()
    assert out[0].startswith(f"MISMATCH {bad}: event {k} (line {k + 1}, type 'estimate'")
    assert any(x.strip().startswith("differs: error_um.radial:") for x in out)
    recorded = json.loads(next(x for x in out if x.strip().startswith("recorded:")).split("recorded: ", 1)[1])
    replayed = json.loads(next(x for x in out if x.strip().startswith("replayed:")).split("replayed: ", 1)[1])
    assert recorded["error_um"]["radial"] == pytest.approx(replayed["error_um"]["radial"] + 0.5)


def test_a_cut_recording_verifies_up_to_the_cut(tmp_path):
    data = (GOLDEN / "insert.jsonl").read_bytes()
    cut = tmp_path / "cut.jsonl"
    cut.write_bytes(data[: len(data) // 2])  # mid-line, mid-insertion
    proc = workcell("replay", "--verify", str(cut))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "the recording was cut" in proc.stdout


def test_a_session_id_is_looked_up_in_the_data_dir_given(tmp_path):
    """As the server's --data-dir: `replay` and `export` find a session id there."""
    sid = "20260101-000000.000-abcdef"
    (tmp_path / "recordings").mkdir()
    (tmp_path / "recordings" / f"{sid}.jsonl").write_bytes((GOLDEN / "insert.jsonl").read_bytes())
    elsewhere = {"WORKCELL_DATA_DIR": str(tmp_path / "elsewhere")}
    assert workcell("replay", "--instant", sid, env=elsewhere).returncode == 2
    proc = workcell("replay", "--instant", "--data-dir", str(tmp_path), sid, env=elsewhere)
    assert proc.returncode == 0 and proc.stdout.startswith(f"recording {sid}: scenario paper-1993"), proc.stderr
    out = tmp_path / "s.mcap"
    proc = workcell("export", sid, "--data-dir", str(tmp_path), "-o", str(out), env=elsewhere)
    assert proc.returncode == 0 and out.stat().st_size > 0, proc.stderr


@pytest.mark.parametrize("args, needle", [
    (["replay", "--verify", "/no/such/file.jsonl"], "no recording"),
    (["replay", "--verify", "no-such-session-id"], "no recording"),
    (["replay", "--speed", "20", "x.jsonl"], "outside 1/8 to 8"),
    (["export", str(GOLDEN / "insert.jsonl"), "--format", "zip"], "invalid choice"),
    (["export", str(GOLDEN / "insert.jsonl"), "--format", "mcap", "-o", "/no/such/folder/s.mcap"], "no folder"),
    (["replay", "--instant", "--start", "100000", str(GOLDEN / "insert.jsonl")], "outside the recording"),
    (["replay", "--instant", "--start", "-1", str(GOLDEN / "insert.jsonl")], "outside the recording"),
    (["export", str(GOLDEN / "insert.jsonl"), "--format", "mcap", "-o", "/"], "cannot write"),
])
def test_bad_input_exits_2_with_one_line(args, needle, tmp_path):
    proc = workcell(*args, env={"WORKCELL_DATA_DIR": str(tmp_path)})
    assert proc.returncode == 2 and proc.stdout == "", proc.stdout + proc.stderr
    assert needle in proc.stderr and "Traceback" not in proc.stderr


def test_not_a_recording_exits_2(tmp_path):
    p = tmp_path / "x.jsonl"
    p.write_text('{"hello": 1}\n')
    proc = workcell("replay", "--verify", str(p))
    assert proc.returncode == 2 and proc.stderr.startswith("workcell: error: ")
    assert "not a workcell recording" in proc.stderr


def test_replay_prints_the_event_log_instantly_or_paced():
    rec = read(GOLDEN / "estop.jsonl")
    stream = [e for e in rec.events if e["type"] not in RECORDER_TYPES]  # not the recorder's own truth lines
    proc = workcell("replay", "--instant", str(GOLDEN / "estop.jsonl"))
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    assert out[0].startswith(f"recording estop: scenario paper-1993, seed 5, {len(rec.events)} events")
    assert any("e-stop ENGAGED" in x for x in out) and any("gripper stopped by the e-stop" in x for x in out)
    assert len(out) == 1 + len(stream)
    assert [float(x.split(" s ")[0]) for x in out[1:]] == pytest.approx([e["t_s"] for e in stream], abs=5e-4)
    t0 = time.monotonic()
    proc = workcell("replay", "--speed", "8", "--json", str(GOLDEN / "estop.jsonl"))
    assert proc.returncode == 0
    assert time.monotonic() - t0 >= rec.duration_s / 8 * 0.8  # paced: about the recording's time at 8x
    assert [json.loads(x) for x in proc.stdout.splitlines()] == stream


def test_replay_by_session_id_in_the_data_folder(tmp_path):
    folder = tmp_path / "recordings"
    folder.mkdir()
    (folder / "mine.jsonl").write_bytes((GOLDEN / "estop.jsonl").read_bytes())
    proc = workcell("replay", "--verify", "mine", env={"WORKCELL_DATA_DIR": str(tmp_path)})
    assert proc.returncode == 0, proc.stdout + proc.stderr
