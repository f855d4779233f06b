"""The `workcell` command line, run as a subprocess the way a user runs it."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.processes import alive, descendants, kill_left, outlived
from twin import cli

REPO = Path(__file__).resolve().parents[1]
# the keys, plus sensing_failed (trials whose sniffing or pass lost a switch, so the strategy
# declined to insert) with its `failures` by reason, `refused` (trials an interlock or a failed step
# stopped part way, by reason), picks_missed (the truth: picks that did not capture the peg),
# spiral_searches (trials whose hole guess missed the hole, so the spiral ran) and
# passes_flagged (least-squares passes whose residual says the beams moved; null for the paper's fit),
# uncertainty (each estimate's predicted sigma beside its observed error; null for the paper's fits)
# and faults (injected, detected, inserted on, false alarms)
ROW_KEYS = {"label", "clearance_um", "chamfer", "margin_um", "attempted", "successful", "success_rate",
            "success_rate_ci95", "paper", "error_um", "cycle_s", "sensing_failed", "failures", "refused",
            "picks_missed",
            "spiral_searches", "passes_flagged", "uncertainty", "faults"}
ERROR_KEYS = {"sniffer", "hole", "peg", "insertion"}
CYCLE_KEYS = {"total", "sniffing", "localization", "transport", "wait"}
LABELS = ["25 um, no chamfer", "26 um, chamfer", "26 um, no chamfer"]


def workcell(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """`python -m workcell ARGS`, from another folder by default (bare scenario
    names must resolve in the repo's scenarios/ wherever the user stands)."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "workcell", *args], check=False, capture_output=True, text=True,
                          cwd=cwd or Path("/"), env=env, timeout=300)


def assert_usage_error(proc: subprocess.CompletedProcess, *needles: str) -> str:
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("workcell: error: "), lines[0]
    for n in needles:
        assert n in lines[0]
    return lines[0]


# ---- schema --------------------------------------------------------------------------------------
def test_schema_is_json_schema():
    proc = workcell("schema")
    assert proc.returncode == 0, proc.stderr
    schema = json.loads(proc.stdout)
    assert schema["title"] == "Scenario"
    assert {"hole", "peg", "crossbeam", "rows", "campaign"} <= set(schema["properties"])
    assert schema["additionalProperties"] is False


# ---- run --json ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper_json() -> subprocess.CompletedProcess:
    return workcell("run", "paper-1993", "--trials", "20", "--json")


def test_run_json_is_one_object_with_the_documented_keys(paper_json):
    assert paper_json.returncode == 0, paper_json.stderr
    assert paper_json.stderr == ""  # no progress bar for a small run off a terminal
    assert paper_json.stdout.endswith("}\n") and paper_json.stdout.count("\n") == 1
    result = json.loads(paper_json.stdout)
    assert list(result) == ["scenario", "seed", "rows"]
    assert result["scenario"] == "paper-1993"
    assert result["seed"] == 1993  # the scenario's campaign.seed
    assert [r["label"] for r in result["rows"]] == LABELS
    for row in result["rows"]:
        assert set(row) == ROW_KEYS
        assert set(row["error_um"]) == ERROR_KEYS
        assert set(row["cycle_s"]) == CYCLE_KEYS
        assert row["attempted"] == 20
        assert 0 <= row["successful"] <= 20
        lo, hi = row["success_rate_ci95"]
        assert 0 <= lo <= row["success_rate"] <= hi <= 1
        for stats in row["error_um"].values():  # informed strategy: every localization is reported
            assert set(stats) >= {"mean", "p95"}
            assert 0 <= stats["mean"] and 0 <= stats["p95"]
    rows = result["rows"]
    assert [r["clearance_um"] for r in rows] == [25.0, 26.0, 26.0]
    assert [r["chamfer"] for r in rows] == [False, True, False]
    assert [r["paper"] for r in rows] == [{"attempted": 100, "successful": 99}, {"attempted": 100, "successful": 99},
                                          {"attempted": 100, "successful": 100}]


def test_same_seed_gives_byte_identical_output(paper_json):
    again = workcell("run", "paper-1993", "--trials", "20", "--json", "--seed", "1993")
    assert again.returncode == 0, again.stderr
    assert again.stdout == paper_json.stdout


def test_another_seed_gives_another_result(paper_json):
    other = workcell("run", "paper-1993", "--trials", "20", "--json", "--seed", "7")
    assert other.returncode == 0, other.stderr
    assert json.loads(other.stdout)["seed"] == 7
    assert other.stdout != paper_json.stdout


def test_run_by_path_and_with_overrides(tmp_path):
    proc = workcell("run", str(REPO / "scenarios" / "paper-1993.toml"), "--trials", "5", "--json",
                    "--set", "rows=[]", "--set", "hole.clearance_um=40", "--set", "scenario.name=\"mine\"",
                    cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["scenario"] == "mine"
    (row,) = result["rows"]
    assert row["label"] == "mine" and row["clearance_um"] == 40.0 and row["paper"] is None


def test_set_shadowed_by_the_rows_says_so():
    proc = workcell("run", "paper-1993", "--trials", "3", "--json", "--set", "hole.clearance_um=40")
    assert proc.returncode == 0, proc.stderr
    assert "workcell: note: --set hole.clearance_um has no effect" in proc.stderr
    assert [r["clearance_um"] for r in json.loads(proc.stdout)["rows"]] == [25.0, 26.0, 26.0]


def test_campaign_trials_from_set_and_from_the_file():
    proc = workcell("run", "paper-1993", "--json", "--set", "campaign.trials=4")
    assert proc.returncode == 0, proc.stderr
    assert [r["attempted"] for r in json.loads(proc.stdout)["rows"]] == [4, 4, 4]


def test_progress_goes_to_stderr_never_stdout():
    proc = workcell("run", "paper-1993", "--set", "rows=[]", "--trials", "5001", "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["rows"][0]["attempted"] == 5001
    assert "5001/5001 trials" in proc.stderr


def test_no_progress_flag():
    proc = workcell("run", "paper-1993", "--set", "rows=[]", "--trials", "5001", "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""


# ---- run, text table -----------------------------------------------------------------------------
def test_text_table_has_one_line_per_row():
    proc = workcell("run", "paper-1993", "--trials", "10")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    header = next(i for i, ln in enumerate(lines) if ln.startswith("label"))
    for col in ("clearance_um", "chamfer", "attempted", "successful", "rate [95% CI]", "paper", "sniffer_um",
                "hole_um", "peg_um", "insertion_um", "total_s", "sniffing_s", "localization_s", "transport_s",
                "wait_s"):
        assert col in lines[header]
    body = lines[header + 1:]
    assert len(body) == 3
    for line, label, paper, chamfer in zip(body, LABELS, ["99/100", "99/100", "100/100"], ["no", "yes", "no"]):
        assert line.startswith(label)
        cells = line[len(label):].split()
        assert cells[1] == chamfer and cells[2] == "10" and paper in cells


def test_baseline_table_has_no_localization_errors():
    proc = workcell("run", "baseline-no-sensing", "--trials", "5")
    assert proc.returncode == 0, proc.stderr
    body = [ln for ln in proc.stdout.splitlines() if ln.startswith(tuple(LABELS))]
    assert len(body) == 3
    for line in body:
        assert line.count(" - ") >= 3  # sniffer, hole, peg: nothing was localized


SCENARIO_NAMES = sorted(p.stem for p in (REPO / "scenarios").glob("*.toml"))
@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_every_scenario_runs(name):
    proc = workcell("run", name, "--trials", "3", "--json")
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)["rows"]) >= 1


# ---- errors --------------------------------------------------------------------------------------
def test_bad_set_path_is_a_one_line_error():
    proc = workcell("run", "paper-1993", "--trials", "2", "--set", "hole.clearence_um=30")
    assert_usage_error(proc, "'hole.clearence_um'", "clearance_um")


def test_bad_set_value_is_a_one_line_error():
    assert_usage_error(workcell("run", "paper-1993", "--set", "hole.clearance_um=-5"), "hole.clearance_um")
    assert_usage_error(workcell("run", "paper-1993", "--set", "hole.clearance_um=[1,"), "hole.clearance_um")
    assert_usage_error(workcell("run", "paper-1993", "--set", "sniffer.mount=wrist"), "sniffer.mount")


def test_set_without_equals_is_a_one_line_error():
    assert_usage_error(workcell("run", "paper-1993", "--set", "hole.clearance_um"), "path.to.key=value")


def test_missing_scenario_file_is_a_one_line_error(tmp_path):
    assert_usage_error(workcell("run", str(tmp_path / "absent.toml")), "absent.toml")


def test_unknown_scenario_name_lists_the_known_ones():
    line = assert_usage_error(workcell("run", "paper-1994"), "paper-1994")
    assert "paper-1993" in line


def test_scenario_that_is_a_directory_is_a_one_line_error(tmp_path):
    assert_usage_error(workcell("run", str(tmp_path)), "directory")


def test_invalid_scenario_file_is_a_one_line_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[hole]\nclearance_um = 25.0\nchamfer = 0.5\n")
    assert_usage_error(workcell("run", str(bad)), "hole.chamfer", "unknown key")
    bad.write_text("[hole\n")
    assert_usage_error(workcell("run", str(bad)), "not valid TOML")
    bad.write_bytes(b"\xff\xfe[hole]\n")
    assert_usage_error(workcell("run", str(bad)), "bad.toml")


@pytest.mark.parametrize("args", [[], ["bogus"], ["run"], ["run", "paper-1993", "--trials", "0"],
                                  ["run", "paper-1993", "--trials", "x"], ["run", "paper-1993", "--seed", "-1"],
                                  # (unbounded, 10**20 trials grew memory without end planning its chunks)
                                  ["run", "paper-1993", "--trials", "99999999999999999999"],
                                  ["run", "paper-1993", "--trials", "10000001"],
                                  ["sweep", "paper-1993", "--vary", "hole.clearance_um=20,30", "--trials", "10000001"],
                                  ["run", "paper-1993", "--workers", "100000"]])
def test_usage_errors_exit_2(args):
    proc = workcell(*args)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert "error:" in proc.stderr


def test_version():
    proc = workcell("--version")
    assert proc.returncode == 0
    assert proc.stdout.startswith("workcell ")


def test_console_script_is_installed():
    script = Path(sys.executable).parent / "workcell"
    assert script.exists(), "the package is not installed in this environment (pip install -e .)"
    proc = subprocess.run([str(script), "run", "paper-1993", "--trials", "2", "--json"], check=False,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["scenario"] == "paper-1993"


# ---- in-process pieces ---------------------------------------------------------------------------
def test_progress_bar_on_a_terminal_redraws_and_erases():
    out = io.StringIO()
    bar = cli.Progress(out, tty=True)
    bar(10, 40)
    bar(40, 40)
    bar.close()
    text = out.getvalue()
    assert text.count("\r") >= 3 and "40/40 trials" in text
    assert text.endswith("\r") and "\n" not in text


def test_progress_off_a_terminal_prints_at_most_every_tenth():
    out = io.StringIO()
    bar = cli.Progress(out, tty=False)
    for done in range(0, 1001, 10):
        bar(done, 1000)
    bar.close()
    lines = out.getvalue().splitlines()
    assert 10 <= len(lines) <= 12
    assert lines[-1].startswith("workcell: 1000/1000 trials")


def test_command_table_has_run_and_schema():
    assert {c.name for c in cli.COMMANDS} >= {"run", "schema"}
    from workcell.cli import COMMANDS
    assert {c.name for c in COMMANDS} == {c.name for c in cli.COMMANDS} | {"serve", "replay", "export"}


def test_workers_give_the_same_result_byte_for_byte():
    """Chunks of 8000 trials each draw from their own stream: 1, 2 or 3 worker
    processes give the same JSON (16,000 trials in all: the pool is used)."""
    out = [workcell("run", "paper-1993", "--trials", "8000", "--set", "rows=[{label='a'}, {label='b'}]",
                    "--json", "--no-progress", "--workers", w) for w in ("1", "2", "3")]
    for p in out:
        assert p.returncode == 0, p.stderr
    assert out[0].stdout == out[1].stdout == out[2].stdout
    assert json.loads(out[0].stdout)["rows"][1]["attempted"] == 8000


def test_the_dask_executor_gives_the_same_result_on_a_cluster():
    """--executor dask: on a LocalCluster of 2 workers that the command starts, and
    on a cluster of our own at --scheduler ADDRESS (on loopback), the JSON is
    byte-identical to one process's."""
    distributed = pytest.importorskip("distributed")  # in the test extra: CI has it
    args = ("run", "paper-1993", "--trials", "8000", "--set", "rows=[{label='a'}, {label='b'}]", "--json",
            "--no-progress")
    local = workcell(*args, "--workers", "1")
    assert local.returncode == 0, local.stderr
    own = workcell(*args, "--executor", "dask", "--workers", "2")
    assert own.returncode == 0, own.stderr
    assert own.stdout == local.stdout
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1") as cluster:
        remote = workcell(*args, "--executor", "dask", "--scheduler", cluster.scheduler_address)
    assert remote.returncode == 0, remote.stderr
    assert remote.stdout == local.stdout


def test_scheduler_without_dask_executor_is_a_usage_error():
    p = workcell("run", "paper-1993", "--trials", "10", "--scheduler", "tcp://127.0.0.1:1")
    assert p.returncode == 2 and "--scheduler is for --executor dask" in p.stderr


def test_ctrl_c_inside_a_compiled_kernel_is_an_interrupt_not_a_traceback(capsys):
    """Ctrl-C landing in the Python that a numba kernel calls back (boxing a returned
    array) reaches the command as a SystemError chained to the KeyboardInterrupt:
    it ends the command as an interrupt (130, one line). A SystemError of any other
    cause is not hidden."""
    def raising(cause):
        def handler(args):
            try:
                raise cause
            except BaseException as err:
                raise SystemError("<function _numba_unpickle> returned a result with an exception set") from err
        return [cli.Command("boom", "raise", lambda p: None, handler)]

    assert cli.main(["boom"], raising(KeyboardInterrupt())) == 130
    assert capsys.readouterr().err.strip() == "workcell: interrupted"
    with pytest.raises(SystemError):
        cli.main(["boom"], raising(ValueError("not a Ctrl-C")))


def _interrupt_pooled(command: list[str], tmp_path: Path, presses: int = 1, after: float = 1.0) -> None:
    """Run `workcell COMMAND --workers 3` (this process and two forked workers,
    beside multiprocessing's resource tracker); `after` s after the workers are
    seen, press Ctrl-C `presses` times 1 ms apart (SIGINT to the foreground process group, as
    a terminal sends it). The command must end with status 130 and one line, and
    leave none of its workers behind."""
    import signal
    import time

    env = dict(os.environ, PYTHONPATH=str(REPO))
    args = [str(tmp_path / "sweep") if a == "OUT" else a for a in command]
    proc = subprocess.Popen([sys.executable, "-m", "workcell", *args,
                             "--workers", "3", "--no-progress"], env=env, cwd="/", stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        kids: set[int] = set()
        while time.monotonic() < deadline and len(_workers(kids)) < 2:
            kids = descendants(proc.pid)
            time.sleep(0.2)
        assert len(_workers(kids)) >= 2, "the workers did not start"
        time.sleep(after)
        for _ in range(presses):
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.001)
        out, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the command did not end within 30 s of {presses} Ctrl-C")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    time.sleep(1.0)
    left = {k for k in kids if alive(k)}
    assert not left, f"workers left behind: {left}"


@pytest.mark.slow
@pytest.mark.parametrize("command", [["run", "paper-1993", "--trials", "400000"],
                                     ["sweep", "paper-1993", "--vary", "hole.clearance_um=20,30", "--trials",
                                      "200000", "--out", "OUT"]], ids=["run", "sweep"])
def test_ctrl_c_on_a_pooled_run_leaves_no_orphan_process(command, tmp_path):
    """Ctrl-C on a campaign or a sweep whose chunks are in worker processes."""
    _interrupt_pooled(command, tmp_path)


@pytest.mark.slow
def test_ctrl_c_pressed_twice_still_ends_a_pooled_run(tmp_path):
    """Two Ctrl-Cs 1 ms apart, four times over, from as the workers start to when they
    are at work. Before the pool noted a Ctrl-C (and raised it once the pool had
    gone), one could land inside the pool's own machinery (its start, its
    shutdown) and leave a worker that never heard the word to end, and the
    command waiting for it for good: 4 tries in 6 hung."""
    for after in (0.0, 0.1, 0.3, 0.6):
        _interrupt_pooled(["run", "paper-1993", "--trials", "400000"], tmp_path, presses=2, after=after)


@pytest.mark.slow
def test_a_killed_command_leaves_no_worker_behind():
    """SIGKILL to the command (no handler runs, no pool shuts down): its workers,
    each watching its owner (twin.pool._end_with), end on their own."""
    import signal
    import time

    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "workcell", "run", "paper-1993", "--trials", "400000",
                             "--workers", "3", "--no-progress"], env=env, cwd="/", stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(_workers(kids)) < 2:
            kids = descendants(proc.pid)
            time.sleep(0.2)
        workers = _workers(kids)
        assert len(workers) >= 2, "the workers did not start"
        time.sleep(1.0)  # at work on their chunks
        proc.kill()
        proc.wait(10)
        assert not outlived(workers), "workers outlived their killed parent"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        kill_left(kids, b"workcell")  # (had the test failed: none outlives it)


def _workers(pids: set[int]) -> set[int]:
    """The pool's workers among pids (forked from the command, not multiprocessing's
    resource tracker)."""
    out = set()
    for p in pids:
        try:
            if b"resource_tracker" not in (Path(f"/proc/{p}") / "cmdline").read_bytes():
                out.add(p)
        except OSError:
            continue
    return out
