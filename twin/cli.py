"""The `workcell` command line.

    workcell schema                       print the scenario JSON Schema
    workcell run SCENARIO [options]       run a Monte Carlo campaign (Table 1)
    workcell budget SCENARIO              which error term dominates
    workcell serve | replay | export      the server, recorded sessions (added by workcell.cli)

Subcommands are entries of the `COMMANDS` table below (name, help, argument
setup, handler). Every error the twin raises on purpose
(`twin.errors.TwinError`) ends the command with
"workcell: error: <message>" on stderr and exit status 2, as argparse does for
usage errors; a traceback means a bug.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from . import __version__
from . import scenario as scn
from .campaign import run_campaign
from .errors import ScenarioError, TwinError
from .folders import NamedFiles
from .pool import EXECUTORS, MAX_WORKERS
from .table import format_table

PROG = "workcell"
#: the repo's scenario folder (this file is twin/cli.py in the repo)
SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"
#: runs with more trials than this (all rows together) show progress even when stderr is not a terminal
PROGRESS_MIN_TRIALS = 5000
EXIT_ERROR = 2


# ---- scenario lookup and overrides ---------------------------------------------------------------
def scenario_dirs() -> list[Path]:
    """Where a bare scenario name is looked up: the repo's scenarios/, then ./scenarios."""
    dirs = [SCENARIO_DIR]
    cwd = Path.cwd() / "scenarios"
    if cwd.resolve() != SCENARIO_DIR:
        dirs.append(cwd)
    return dirs


def scenario_names() -> list[str]:
    return sorted({n for d in scenario_dirs() for n in NamedFiles(d, ".toml", "scenario").names()})


def resolve_scenario(arg: str) -> Path:
    """A scenario argument is a path to a TOML file, or a bare name such as
    `paper-1993` for scenarios/paper-1993.toml."""
    p = Path(arg)
    if p.is_dir():
        raise ScenarioError(f"{arg!r} is a directory, not a scenario file")
    if p.exists():
        return p
    bare = arg and "/" not in arg and os.sep not in arg
    if not bare:
        return p  # scenario.load says that there is no such file
    stem = arg.removesuffix(".toml")
    for d in scenario_dirs():
        cand = NamedFiles(d, ".toml", "scenario").find(stem)
        if cand is not None:
            return cand
    known = ", ".join(scenario_names()) or "none"
    raise ScenarioError(f"no scenario {arg!r}: not a file, nor a name in {SCENARIO_DIR}/ (known: {known})")


def parse_sets(items: list[str]) -> dict[str, Any]:
    """`--set path.to.key=value` items -> {path: value}; the last one of a path wins."""
    out: dict[str, Any] = {}
    for item in items:
        path, sep, text = item.partition("=")
        path = path.strip()
        if not sep or not path:
            raise ScenarioError(f"--set {item!r}: expected path.to.key=value")
        try:
            out[path] = scn.parse_value(text.strip())
        except ScenarioError as err:
            raise ScenarioError(f"--set {path}: {err}") from None
    return out


def load_scenario(arg: str, overrides: dict[str, Any]) -> scn.Scenario:
    path = resolve_scenario(arg)
    try:
        return scn.load(path, overrides)
    except (OSError, UnicodeDecodeError) as err:  # FileNotFoundError is handled by scenario.load
        reason = getattr(err, "strerror", None) or str(err)
        raise ScenarioError(f"cannot read scenario file {str(path)!r}: {reason}") from None


def _overlaps(a: str, b: str) -> bool:
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def shadowed_sets(sc: scn.Scenario, overrides: dict[str, Any]) -> dict[str, list[str]]:
    """--set paths that a row's own `set` overrides again (the row wins), with those rows' labels."""
    out: dict[str, list[str]] = {}
    for path in overrides:
        labels = [r.label for r in sc.rows if any(_overlaps(path, k) for k in r.set)]
        if labels:
            out[path] = labels
    return out


# ---- progress on stderr --------------------------------------------------------------------------
class Progress:
    """`progress(done, total)` for run_campaign. On a terminal, a bar redrawn in
    place (and erased at the end); elsewhere, a line at most every 10 %."""

    WIDTH = 30

    def __init__(self, stream: TextIO, tty: bool):
        self.stream, self.tty = stream, tty
        self.t0 = time.monotonic()
        self.last_decile = -1
        self.drawn = False

    def __call__(self, done: int, total: int) -> None:
        frac = done / total if total else 1.0
        elapsed = time.monotonic() - self.t0
        text = f"{done}/{total} trials ({100 * frac:.0f} %), {elapsed:.1f} s"
        if self.tty:
            fill = round(self.WIDTH * frac)
            self.stream.write(f"\r[{'#' * fill}{'.' * (self.WIDTH - fill)}] {text}")
            self.drawn = True
        else:
            decile = int(10 * frac)
            if decile == self.last_decile and done < total:
                return
            self.last_decile = decile
            self.stream.write(f"{PROG}: {text}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.drawn:
            self.stream.write("\r" + " " * (self.WIDTH + 60) + "\r")
            self.stream.flush()


# ---- subcommands ---------------------------------------------------------------------------------
def _int_in(lo: int, hi: int | None, words: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"must be {words}: {v}")
        return v
    return parse


_positive_int = _int_in(1, None, "at least 1")
_non_negative_int = _int_in(0, None, "0 or more")
_trials = _int_in(1, scn.MAX_TRIALS, f"1 to {scn.MAX_TRIALS:,} (a scenario's campaign.trials at most)")
_workers = _int_in(1, MAX_WORKERS, f"1 to {MAX_WORKERS}")


def configure_schema(p: argparse.ArgumentParser) -> None:
    pass


def cmd_schema(args: argparse.Namespace) -> int:
    sys.stdout.write(scn.json_schema() + "\n")
    return 0


def configure_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO",
                   help="a scenario TOML file, or a name in scenarios/ (e.g. paper-1993)")
    p.add_argument("--trials", type=_trials, metavar="N",
                   help="trials per row (default: the scenario's campaign.trials)")
    p.add_argument("--seed", type=_non_negative_int, metavar="S",
                   help="random seed (default: the scenario's campaign.seed); same seed, same result")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                   help="override a parameter, e.g. --set hole.clearance_um=30 (repeatable; "
                        "VALUE is a TOML value; a row's own setting of the same key wins)")
    p.add_argument("--json", action="store_true",
                   help="print the result as one JSON object on stdout instead of a table")
    p.add_argument("--no-progress", action="store_true", help="never draw the progress bar")
    _configure_workers(p)


def _configure_workers(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=_workers, default=min(os.cpu_count() or 1, MAX_WORKERS), metavar="N",
                   help="processes at work on the chunks of 8000 trials: this one and N - 1 workers "
                        f"(default: the number of cores, {os.cpu_count() or 1} here); the same seed gives the "
                        "same result for any N")
    p.add_argument("--executor", choices=list(EXECUTORS), default="process",
                   help="where the chunks run: local worker processes, or a dask.distributed cluster "
                        "(pip install -e '.[distributed]')")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --executor dask: the scheduler, e.g. tcp://10.0.0.5:8786 (default: a LocalCluster "
                        "of --workers processes on this machine)")


def _pool_args(args: argparse.Namespace) -> dict[str, Any]:
    """--workers, --executor and --scheduler, checked, as run_campaign's keywords."""
    if args.scheduler and args.executor != "dask":
        raise ScenarioError("--scheduler is for --executor dask")
    return {"workers": args.workers, "executor": args.executor, "scheduler": args.scheduler}


def configure_sweep(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO", help="a scenario TOML file, or a name in scenarios/")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=START:STOP:N|KEY=V1,V2",
                   help="an axis of the grid (repeatable; default: the scenario's [sweep] table)")
    p.add_argument("--trials", type=_trials, metavar="N", help="trials per point (default: the "
                   "scenario's sweep.trials, else campaign.trials)")
    p.add_argument("--seed", type=_non_negative_int, metavar="S", help="the seed of every point")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                   help="override a parameter of the base scenario (repeatable)")
    p.add_argument("--out", type=Path, metavar="DIR", help="where sweep.json, sweep.csv and sweep.png go "
                   "(default: ./sweep-SCENARIO)")
    p.add_argument("--no-progress", action="store_true", help="never draw the progress bar")
    _configure_workers(p)


def _progress(args: argparse.Namespace, total: int) -> Progress | None:
    """The progress bar of `total` trials: on a terminal, or elsewhere for more than
    PROGRESS_MIN_TRIALS; never with --no-progress."""
    if args.no_progress or not (_isatty(sys.stderr) or total > PROGRESS_MIN_TRIALS):
        return None
    return Progress(sys.stderr, _isatty(sys.stderr))


def cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import axes_of, plan, prepare, run_sweep, write

    sc = load_scenario(args.scenario, parse_sets(args.sets))
    axes = axes_of(sc, args.vary)
    trials = args.trials or (sc.sweep.trials if sc.sweep and sc.sweep.trials else sc.campaign.trials)
    seed = args.seed if args.seed is not None else sc.campaign.seed
    planned = plan(sc, axes)
    out = prepare(args.out or Path(f"sweep-{sc.scenario.name}"))  # before the trials, not after them
    progress = _progress(args, trials * len(planned[0]))
    try:
        result = run_sweep(sc, axes, trials, seed, progress, **_pool_args(args), planned=planned)
    finally:
        if progress is not None:
            progress.close()
    paths = write(result, out)
    n = len(result["points"])
    sys.stdout.write(f"{n} points x {trials} trials: {', '.join(str(p) for p in paths.values())}\n")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    overrides = parse_sets(args.sets)
    sc = load_scenario(args.scenario, overrides)
    for path, labels in shadowed_sets(sc, overrides).items():
        _note(f"--set {path} has no effect in rows {', '.join(map(repr, labels))}, which set it themselves")
    trials = args.trials if args.trials is not None else sc.campaign.trials
    seed = args.seed if args.seed is not None else sc.campaign.seed
    progress = _progress(args, trials * max(1, len(sc.rows)))
    try:
        result = run_campaign(sc, trials=trials, seed=seed, progress=progress, **_pool_args(args))
    finally:
        if progress is not None:
            progress.close()
    if args.json:
        sys.stdout.write(json.dumps(result, sort_keys=False) + "\n")
    else:
        sys.stdout.write(format_table(result))
    return 0


def configure_budget(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO", help="a scenario TOML file, or a name in scenarios/")
    p.add_argument("--row", metavar="LABEL", help="the table row to analyse (default: the first)")
    p.add_argument("--trials", type=_positive_int, default=2000, metavar="N", help="trials per run (2000)")
    p.add_argument("--seed", type=_non_negative_int, metavar="S", help="random seed (default: the scenario's)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                   help="override a parameter of the base scenario (repeatable)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def cmd_budget(args: argparse.Namespace) -> int:
    from .budget import error_budget, format_budget

    sc = load_scenario(args.scenario, parse_sets(args.sets))
    if sc.rows:
        labels = [r.label for r in sc.rows]
        if args.row is not None and args.row not in labels:
            raise ScenarioError(f"no row {args.row!r}; rows: {', '.join(map(repr, labels))}")
        row = sc.rows[labels.index(args.row) if args.row is not None else 0]
        sc = scn.row_scenario(sc, row)
    elif args.row is not None:
        raise ScenarioError("this scenario has no rows")
    seed = args.seed if args.seed is not None else sc.campaign.seed
    result = error_budget(sc, args.trials, seed)
    sys.stdout.write(json.dumps(result) + "\n" if args.json else format_budget(result))
    return 0


@dataclass(frozen=True)
class Command:
    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    handler: Callable[[argparse.Namespace], int]


#: The twin's subcommands; `workcell NAME` runs `handler(args)`, whose return is the exit status.
#: The `workcell` command (`workcell.cli`) adds the server's (serve, replay, export).
COMMANDS: list[Command] = [
    Command("schema", "print the scenario file JSON Schema", configure_schema, cmd_schema),
    Command("run", "run a Monte Carlo campaign of a scenario and print its table", configure_run, cmd_run),
    Command("budget", "which error term dominates the insertion error (each term off, and alone)",
            configure_budget, cmd_budget),
    Command("sweep", "a campaign at every point of a grid of parameters: sweep.json, .csv and .png",
            configure_sweep, cmd_sweep),
]


def build_parser(commands: list[Command] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Workcell Twin: a digital twin of Paulos & Canny's peg-in-hole cell.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for c in COMMANDS if commands is None else commands:
        p = sub.add_parser(c.name, help=c.help, description=c.help)
        c.configure(p)
        p.set_defaults(handler=c.handler)
    return parser


# ---- entry point ---------------------------------------------------------------------------------
def _isatty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _one_line(text: str) -> str:
    return " ".join(text.split("\n")).strip()


def _note(message: str) -> None:
    sys.stderr.write(f"{PROG}: note: {_one_line(message)}\n")


def _caused_by_ctrl_c(err: BaseException) -> bool:
    """Whether a KeyboardInterrupt is behind err: Ctrl-C landing in Python code that
    a compiled kernel calls back (numba's boxing of a returned array) surfaces as a
    SystemError ("returned a result with an exception set") chained to it."""
    seen: set[int] = set()
    e: BaseException | None = err
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def main(argv: list[str] | None = None, commands: list[Command] | None = None) -> int:
    args = build_parser(commands).parse_args(argv)  # usage errors exit 2 here
    try:
        return args.handler(args)
    except TwinError as err:
        sys.stderr.write(f"{PROG}: error: {_one_line(str(err))}\n")
        return EXIT_ERROR
    except (KeyboardInterrupt, SystemError) as err:
        if not _caused_by_ctrl_c(err):
            raise
        sys.stderr.write(f"\n{PROG}: interrupted\n")
        return 130
    except BrokenPipeError:  # e.g. `workcell schema | head`
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
