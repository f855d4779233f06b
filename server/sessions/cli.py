"""`workcell replay` and `workcell export`: recorded sessions from the command line.

    workcell replay RECORDING                 print the event log, paced at the recorded speed
    workcell replay RECORDING --speed 4       ... four times faster (1/8 to 8)
    workcell replay RECORDING --instant       ... all at once
    workcell replay --verify RECORDING        re-run the commands on a fresh cell; exit 0 match, 1 mismatch
    workcell export RECORDING --format mcap -o session.mcap      for Foxglove
    workcell export RECORDING --format html -o session.html      a self-contained viser page (offline)
    workcell export RECORDING --format viser -o session.viser    viser's scene recording file
    workcell export RECORDING --partial ...   a damaged recording: what precedes the damage (exit 3)

RECORDING is a file, or the id of a session in the data folder (--data-dir,
else $WORKCELL_DATA_DIR, else ~/.local/share/workcell-twin; recordings/ inside it).
Bad input (no such file, not a recording) exits 2 with one `workcell: error:` line.
Export refuses a damaged recording (a line unreadable or off its chain): exit 1,
nothing written; with --partial it writes what precedes the damage and exits 3.
Nothing heavy is imported until a command runs (the `workcell` parser is built
for every subcommand).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from fractions import Fraction
from pathlib import Path

SPEED_MIN, SPEED_MAX = 0.125, 8.0
#: export's exit statuses beyond 0 (written) and 2 (bad input): a damaged recording, nothing
#: written; a damaged recording's part before the damage written (--partial)
EXIT_DAMAGED, EXIT_PARTIAL = 1, 3
FORMATS = {"mcap": ".mcap", "html": ".html", "viser": ".viser"}


def speed(text: str) -> float:
    """`2`, `0.5`, `1/8` or `4x`: a playback speed from 1/8 to 8."""
    try:
        v = float(Fraction(text.strip().lower().removesuffix("x")))
    except (ValueError, ZeroDivisionError):
        raise argparse.ArgumentTypeError(f"not a speed: {text!r} (e.g. 2, 0.5, 1/8)") from None
    if not SPEED_MIN <= v <= SPEED_MAX:
        raise argparse.ArgumentTypeError(f"speed {text} is outside 1/8 to 8")
    return v


def recordings_dir(data_dir: Path | None = None) -> Path:
    """The recordings of `data_dir` (--data-dir), else of $WORKCELL_DATA_DIR, else of
    the user's data folder: where `workcell serve` records them."""
    from server.settings import user_data_dir

    base = os.environ.get("WORKCELL_DATA_DIR", "").strip()
    return (data_dir or (Path(base) if base else user_data_dir())) / "recordings"


def resolve(arg: str, data_dir: Path | None = None) -> Path:
    """A recording's file from a path or a session id (in `data_dir`'s recordings)."""
    from server.sessions.format import ID_RE, RecordingError, SessionStore

    p = Path(arg)
    if p.exists() or not ID_RE.fullmatch(arg):
        return p
    store = SessionStore(recordings_dir(data_dir))
    if arg in store.ids():
        return store.path(arg)
    raise RecordingError(f"no recording {arg!r}: not a file, nor a session in {store.folder}/")


# ---- replay ------------------------------------------------------------------------------------------
def _configure_recording(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", metavar="RECORDING", help="a recording file (.jsonl) or a session id")
    p.add_argument("--data-dir", type=Path, metavar="DIR", help="where a session id is looked up, as the server's "
                   "--data-dir (default: $WORKCELL_DATA_DIR, else ~/.local/share/workcell-twin)")


def configure_replay(p: argparse.ArgumentParser) -> None:
    _configure_recording(p)
    p.add_argument("--verify", action="store_true",
                   help="re-execute the recorded commands on a fresh cell (recorded scenario and seed) and report "
                        "whether every event matches; exit 0 on a match, 1 on a mismatch")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=speed, default=1.0, metavar="X",
                      help="simulated seconds per wall second, 1/8 to 8 (default 1)")
    pace.add_argument("--instant", action="store_true", help="print the whole log at once")
    p.add_argument("--start", type=float, default=0.0, metavar="S", help="begin at simulated time S")
    p.add_argument("--json", action="store_true", help="print the events as JSON lines instead of text")


def cmd_replay(args: argparse.Namespace) -> int:
    from server.sessions.format import RECORDER_TYPES, read

    path = resolve(args.recording, args.data_dir)
    if args.verify:
        return _verify(path)
    from server.sessions.playstate import Timeline, describe

    rec = read(path)
    tl = Timeline(rec)
    if not 0 <= args.start <= tl.duration_s + 1e-9:
        from twin.errors import TwinError

        raise TwinError(f"--start {args.start:g} is outside the recording (0 to {tl.duration_s:.3f} s)")
    out = sys.stdout
    if not args.json:
        out.write(f"recording {rec.id}: scenario {rec.scenario_name}, seed {rec.seed}, {len(rec.events)} events, "
                  f"{tl.duration_s:.3f} s simulated{' (CUT: ' + _cut_text(rec) + ')' if rec.cut else ''}\n")
        out.flush()
    wall0, t0 = time.monotonic(), args.start
    for i, ev in enumerate(tl.events):
        if ev.get("type") in RECORDER_TYPES or tl.times[i] < t0 - 1e-9:
            continue
        if not args.instant:
            due = wall0 + (tl.keys[i] - t0) / args.speed
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        if args.json:
            out.write(json.dumps(ev, separators=(",", ":")) + "\n")
        else:
            out.write(f"{tl.times[i]:10.3f} s  {describe(ev)}\n")
        out.flush()
    if rec.cut:
        sys.stderr.write(f"workcell: note: {rec.id} was cut: {_cut_text(rec)}\n")
    return 0


def _cut_text(rec) -> str:
    if rec.truncated:
        return "its last line is incomplete (the recording process died mid-write); read up to the last whole line"
    if rec.damaged_line is not None:
        return f"line {rec.damaged_line} is not readable; read up to it"
    return "it has no end line (the recording process died, or is still recording)"


def _verify(path: Path) -> int:
    from server.sessions.verify import verify

    v = verify(path)
    rec = v.recording
    out = sys.stdout
    if v.ok:
        out.write(f"verified {path}: all {v.compared} events match (scenario {rec.scenario_name}, seed {rec.seed})"
                  f"{'; ' + v.note if v.note else ''}\n")
        return 0
    if v.recorded is None and v.replayed is None and rec.damaged_line is not None:
        out.write(f"MISMATCH {path}: line {rec.damaged_line} is damaged ({rec.damage}); the {v.compared} events "
                  "before it match\n")
        for d in v.diffs:
            out.write(f"  {d}\n")
        return 1
    where = (f"event {v.index + 1} (line {v.line}, type {v.recorded.get('type')!r}, t = {v.recorded.get('t_s')} s)"
             if v.recorded is not None else "after the last recorded event")
    out.write(f"MISMATCH {path}: {where} differs, after {v.compared} matching events"
              f"{'; ' + v.note if v.note else ''}\n")
    for d in v.diffs[:12]:
        out.write(f"  differs: {d}\n")
    if len(v.diffs) > 12:
        out.write(f"  ... and {len(v.diffs) - 12} more\n")
    out.write(f"  recorded: {json.dumps(v.recorded, separators=(',', ':'))}\n")
    out.write(f"  replayed: {json.dumps(v.replayed, separators=(',', ':'))}\n")
    return 1


# ---- export --------------------------------------------------------------------------------------------
def configure_export(p: argparse.ArgumentParser) -> None:
    _configure_recording(p)
    p.add_argument("--format", choices=sorted(FORMATS), default="mcap",
                   help="mcap (Foxglove), html (a self-contained viser page, offline) or viser (.viser file)")
    p.add_argument("-o", "--output", type=Path, metavar="FILE", help="where to write (default: ID.EXT here)")
    p.add_argument("--fps", type=float, default=None, metavar="N",
                   help="pose samples per simulated second (default: 20 for mcap, 10 for viser)")
    p.add_argument("--partial", action="store_true",
                   help=f"a damaged recording (a line unreadable or off its chain): export what precedes the "
                        f"damage and exit {EXIT_PARTIAL}, instead of writing nothing and exiting {EXIT_DAMAGED}")


def cmd_export(args: argparse.Namespace) -> int:
    from server.sessions import export
    from server.sessions.format import read
    from twin.errors import TwinError

    rec = read(resolve(args.recording, args.data_dir))
    out = args.output or Path(f"{rec.id}{FORMATS[args.format]}")
    if args.fps is not None and not 0.5 <= args.fps <= 120:
        raise TwinError(f"--fps {args.fps} is outside 0.5 to 120")
    if not out.parent.is_dir():  # said before the export's work, not after it
        raise TwinError(f"-o {str(out)!r}: no folder {str(out.parent)!r}")
    damaged = rec.damaged_line is not None
    if damaged and not args.partial:
        sys.stderr.write(f"workcell: error: {rec.id}: line {rec.damaged_line} is damaged ({rec.damage}); the "
                         f"recording cannot be trusted from there on, and nothing was written (--partial writes "
                         f"the {len(rec.events)} events before it, exit {EXIT_PARTIAL})\n")
        return EXIT_DAMAGED
    with contextlib.redirect_stdout(sys.stderr):  # viser's banner is not the command's output
        data, info = export.export(rec, args.format, fps=args.fps)
    try:
        out.write_bytes(data)
    except OSError as err:
        raise TwinError(f"-o {str(out)!r}: cannot write: {err.strerror or err}") from None
    sys.stdout.write(f"wrote {out} ({len(data)} bytes, {args.format}: {info})\n")
    if damaged:
        sys.stderr.write(f"workcell: partial: {rec.id}: line {rec.damaged_line} is damaged ({rec.damage}); wrote "
                         f"the {len(rec.events)} events before it, not what follows\n")
        return EXIT_PARTIAL
    return 0
