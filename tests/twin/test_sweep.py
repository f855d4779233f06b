"""twin.sweep: the grid, its points' campaigns, and the files a sweep writes."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from twin.errors import ScenarioError
from twin.scenario import Scenario
from twin.sweep import grid, parse_axis, run_sweep, write

REPO = Path(__file__).resolve().parents[2]


def test_axes_and_grid():
    assert parse_axis("hole.clearance_um=10:40:4") == ("hole.clearance_um", [10.0, 20.0, 30.0, 40.0])
    assert parse_axis("strategy.hole_pattern=paper,two_diameters")[1] == ["paper", "two_diameters"]
    assert parse_axis("crossbeam.n.angle_deg=30, 40")[1] == [30, 40]
    pts = grid([("a", [1, 2]), ("b", ["x", "y", "z"])])
    assert pts[:4] == [{"a": 1, "b": "x"}, {"a": 1, "b": "y"}, {"a": 1, "b": "z"}, {"a": 2, "b": "x"}]
    for bad in ("nokey", "k=", "k=1:2", "k=a:b:3", "k=1:2:0", "k=1:2:3:4"):
        with pytest.raises(ScenarioError, match=f"^vary '{bad}'"):
            parse_axis(bad)
    with pytest.raises(ScenarioError, match="KEY=START:STOP:N"):  # a value that is no TOML: the forms named
        parse_axis("k=1:2")
    with pytest.raises(ScenarioError, match="each key once"):
        grid([("a", [1]), ("a", [2])])


def test_a_sweep_point_is_the_campaign_of_its_settings(tmp_path):
    """Each point equals `workcell run` with the point's --set (the same seed), and
    the files hold every point."""
    from twin.campaign import run_campaign
    from twin.scenario import apply_overrides, validate

    sc = Scenario()
    res = run_sweep(sc, [parse_axis("hole.clearance_um=15,30"), parse_axis("strategy.hole_pattern=paper,"
                                                                            "two_diameters")], 300, 5)
    assert len(res["points"]) == 4
    p = res["points"][2]
    assert p["settings"] == {"hole.clearance_um": 30, "strategy.hole_pattern": "paper"}
    alone = run_campaign(validate(apply_overrides(sc.model_dump(exclude={"rows", "sweep"}), p["settings"])),
                         trials=300, seed=5)["rows"][0]
    assert p["successful"] == alone["successful"] and p["error_um"] == alone["error_um"]
    assert res["points"][0]["success_rate"] < p["success_rate"]  # 15 um is harder than 30
    paths = write(res, tmp_path / "out")
    assert json.loads(paths["json"].read_text())["points"][3]["settings"]["strategy.hole_pattern"] == "two_diameters"
    with paths["csv"].open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and float(rows[2]["success_rate"]) == p["success_rate"]
    assert paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and paths["png"].stat().st_size > 10_000


def test_workcell_sweep_runs_a_scenario_sweep_table(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "workcell", "sweep", "sweep-beam-angles", "--trials", "50",
                           "--out", str(tmp_path / "s"), "--no-progress", "--workers", "1"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert len(data["points"]) == 20 and data["axes"][0]["key"] == "crossbeam.n.angle_deg"
    bad = subprocess.run([sys.executable, "-m", "workcell", "sweep", "paper-1993", "--vary", "no.such_key=1,2",
                          "--out", str(tmp_path / "x")], capture_output=True, text=True, cwd=tmp_path)
    assert bad.returncode == 2 and "unknown parameter 'no.such_key'" in bad.stderr


def test_workcell_sweep_refuses_a_folder_it_cannot_write_before_it_runs(tmp_path):
    """--out a file: one line, status 2, at once (10,000,000 trials a point would
    take hours: the folder is checked before them), and nothing written."""
    (tmp_path / "a-file").write_text("x")
    proc = subprocess.run([sys.executable, "-m", "workcell", "sweep", "paper-1993", "--vary", "hole.clearance_um=20,30",
                           "--trials", "10000000", "--out", str(tmp_path / "a-file")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert proc.returncode == 2 and proc.stderr.strip() == \
        f"workcell: error: the sweep's folder '{tmp_path / 'a-file'}' is a file", proc.stderr
    assert (tmp_path / "a-file").read_text() == "x"


def test_a_small_sweep_off_a_terminal_prints_no_progress(tmp_path):
    """The rule `workcell run` follows: progress on a terminal, or beyond 5000 trials."""
    proc = subprocess.run([sys.executable, "-m", "workcell", "sweep", "paper-1993", "--vary", "hole.clearance_um=20,30",
                           "--trials", "50", "--out", str(tmp_path / "s"), "--workers", "1"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
