"""`workcell`: the twin's subcommands (`twin.cli.COMMANDS`: run, schema,
budget) and the server's (serve, replay, export), each the server's own
configure/handler pair. The server's modules are imported when their command
is built or run, so `workcell run` never loads the web stack."""

from __future__ import annotations

import argparse
import sys

from twin import cli as twin_cli
from twin.cli import Command


def _serve_configure(p: argparse.ArgumentParser) -> None:
    from server.main import configure

    configure(p)


def _serve(args: argparse.Namespace) -> int:
    from server.main import run_from_args

    return run_from_args(args)


def _replay_configure(p: argparse.ArgumentParser) -> None:
    from server.sessions.cli import configure_replay

    configure_replay(p)


def _replay(args: argparse.Namespace) -> int:
    from server.sessions.cli import cmd_replay

    return cmd_replay(args)


def _export_configure(p: argparse.ArgumentParser) -> None:
    from server.sessions.cli import configure_export

    configure_export(p)


def _export(args: argparse.Namespace) -> int:
    from server.sessions.cli import cmd_export

    return cmd_export(args)


SERVER_COMMANDS: list[Command] = [
    Command("replay", "play a recorded session's event log, or --verify it against a re-run",
            _replay_configure, _replay),
    Command("export", "export a recorded session to MCAP (Foxglove) or a viser recording",
            _export_configure, _export),
    Command("serve", "serve the cell: REST API and console, with the 3D viewer beside it",
            _serve_configure, _serve),
]
COMMANDS: list[Command] = twin_cli.COMMANDS + SERVER_COMMANDS


def main(argv: list[str] | None = None) -> int:
    return twin_cli.main(argv, COMMANDS)


if __name__ == "__main__":
    sys.exit(main())
