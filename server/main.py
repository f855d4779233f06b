"""`workcell serve` / `python -m server`: run the API, console and 3D viewer.

This module imports no web framework until `serve` runs, so the command line
can build its parser cheaply."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import logging
import sys
from pathlib import Path

from server.settings import MAX_CAMPAIGN_PROCESSES, Settings

PROG = "workcell serve"
#: the server process's GIL switch interval (s): the e-stop's p99 under a sweep being checked, 100 e-stops
#: each (benchmarks/estop_under_load.py --cases sweep, one run each, 2 cores): 5 ms (Python's default)
#: 68-107 ms through the stop line, 0.5 ms 24 ms, 0.2 ms 14 ms
SWITCH_INTERVAL_S = 0.0002


def _time_scale(text: str) -> float | str:
    if text.strip().lower() == "instant":
        return "instant"
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number nor 'instant': {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number: {text!r}")
    return v


def _processes(text: str) -> int:
    """--campaign-processes: a whole number within the setting's range."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if not 1 <= n <= MAX_CAMPAIGN_PROCESSES:
        raise argparse.ArgumentTypeError(f"must be 1 to {MAX_CAMPAIGN_PROCESSES}: {text!r}")
    return n


def configure(p: argparse.ArgumentParser) -> None:
    d = Settings()
    p.add_argument("--host", help=f"bind address (default {d.host}; anything but loopback needs a token)")
    p.add_argument("--port", type=int, help=f"API and console port (default {d.port})")
    p.add_argument("--viewer-port", type=int, help=f"3D viewer port (default {d.viewer_port}; 0 picks a free one)")
    p.add_argument("--estop-port", type=int, metavar="PORT",
                   help="the stop line's port: POST /api/estop there engages the e-stop on a listener and threads "
                        "of its own, whatever the load on the API (default: the API's port + 1; a free port when "
                        "--port is 0; 0 picks a free one)")
    p.add_argument("--no-viewer", action="store_true", help="do not start the 3D viewer")
    p.add_argument("--viewer-host", help=f"the 3D viewers' bind address (default {d.viewer_host}: the viewers have "
                                         "no token, so anything else exposes them to whoever reaches it)")
    p.add_argument("--scenario", help=f"scenario name in scenarios/ (default {d.scenario})")
    p.add_argument("--seed", type=int, help=f"the cell's seed (default {d.seed})")
    p.add_argument("--time-scale", type=_time_scale, metavar="X|instant",
                   help="simulated seconds per wall second while motions play (default 1; 'instant' does not wait)")
    p.add_argument("--token", help="bearer token for POST/DELETE (default: $WORKCELL_TOKEN)")
    p.add_argument("--data-dir", type=Path,
                   help="where recordings go (default: $WORKCELL_DATA_DIR, else ~/.local/share/workcell-twin)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="a Host name the API also answers to (repeatable; loopback names and --host always)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="HOST:PORT",
                   help="another page origin that may send state-changing requests (repeatable)")
    p.add_argument("--campaign-processes", type=_processes, metavar="N",
                   help=f"worker processes per campaign or sweep job (default: the number of cores, "
                        f"{d.campaign_processes} here)")
    p.add_argument("--max-connections", type=int, metavar="N",
                   help=f"open API connections at once; beyond, 503 with Retry-After (default {d.max_connections})")
    p.add_argument("--max-event-streams", type=int, metavar="N",
                   help=f"event-stream clients at once; beyond, 503 with Retry-After (default {d.max_event_streams})")
    p.add_argument("--header-timeout", type=float, metavar="S", dest="header_timeout_s",
                   help=f"seconds a request may take to send its headers (default {d.header_timeout_s:g})")
    p.add_argument("--idle-timeout", type=float, metavar="S", dest="idle_timeout_s",
                   help=f"seconds a connection may send nothing, between requests or in a body "
                        f"(default {d.idle_timeout_s:g})")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])


def stop_line_port(args: argparse.Namespace) -> int:
    """--estop-port, else the API's port + 1 (a free port when the API's is picked free, or is the last)."""
    if getattr(args, "estop_port", None) is not None:
        return args.estop_port
    port = args.port if args.port is not None else Settings().port
    return port + 1 if 0 < port < 65535 else 0


def settings_from_args(args: argparse.Namespace) -> Settings:
    return Settings.from_env(host=args.host, port=args.port, viewer_port=args.viewer_port,
                             estop_port=stop_line_port(args),
                             viewer_host=getattr(args, "viewer_host", None),
                             viewer=False if args.no_viewer else None, scenario=args.scenario, seed=args.seed,
                             time_scale=args.time_scale, token=args.token, data_dir=args.data_dir,
                             allow_hosts=tuple(getattr(args, "allow_host", None) or ()) or None,
                             allow_origins=tuple(getattr(args, "allow_origin", None) or ()) or None,
                             campaign_processes=getattr(args, "campaign_processes", None),
                             **{k: getattr(args, k, None) for k in ("max_connections", "max_event_streams",
                                                                    "header_timeout_s", "idle_timeout_s")})


def check_data_dir(data_dir: Path) -> None:
    """The server records every session into data_dir/recordings (and sweeps into
    data_dir/sweeps): made now, or a TwinError saying why it cannot be."""
    from twin.folders import writable_folder

    for sub in ("recordings", "sweeps"):
        writable_folder(data_dir / sub, f"the data folder's {sub}/")


def check_port(host: str, port: int | None, what: str) -> None:
    """A TwinError saying why `port` cannot be listened on (in use, not allowed), or nothing."""
    import socket

    from twin.errors import TwinError

    if not port:
        return
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as err:
            raise TwinError(f"{what} {port} on {host}: {err.strerror or err}") from None


def uvicorn_config(app, settings: Settings, log_level: str = "info"):
    """uvicorn's configuration for the API: its connections bounded (server.transport),
    the open-file limit raised so that those bounds, not it, hold."""
    import uvicorn

    from server.transport import FD_RESERVE, protocol_class, raise_fd_limit

    limit = raise_fd_limit(settings.max_connections + settings.max_event_streams + FD_RESERVE)
    connections = settings.max_connections
    if limit < connections + FD_RESERVE:
        connections = max(16, limit - FD_RESERVE)
        logging.getLogger("workcell.server").warning(
            "the open-file limit is %d: serving at most %d connections at once (not %d)", limit, connections,
            settings.max_connections)
    return uvicorn.Config(app, host=settings.host, port=settings.port, log_level=log_level,
                          timeout_graceful_shutdown=3, lifespan="on", timeout_keep_alive=settings.idle_timeout_s,
                          http=protocol_class(settings.header_timeout_s, settings.idle_timeout_s, connections))


def serve(settings: Settings, log_level: str = "info") -> int:
    why = settings.check_exposure()
    if why:
        sys.stderr.write(f"{PROG}: error: {why}\n")
        return 2
    from server.hosting.scenarios import ScenarioRegistry
    from twin.errors import TwinError

    try:  # a wrong scenario, or a data folder it cannot record into, is a usage error, not a failed startup
        ScenarioRegistry(settings.scenario_dir).load(settings.scenario)
        check_data_dir(settings.data_dir)
        check_port(settings.host, settings.estop_port, "the stop line's port (--estop-port)")
    except TwinError as err:
        sys.stderr.write(f"{PROG}: error: {err}\n")
        return 2
    import uvicorn

    from server.app import create_app
    from server.hosting.stopline import ESTOP_PATH
    from server.transport import quiet_accept_errors

    app = create_app(settings)

    class Server(uvicorn.Server):
        async def startup(self, sockets=None) -> None:
            quiet_accept_errors(asyncio.get_running_loop())
            await super().startup(sockets)
            # what is alive once started (the imports' objects, numba's compiler among them: ~150,000)
            # is exempt from the cyclic collector, whose full passes otherwise stop every thread for
            # ~60 ms (measured), a jog's round trip and the e-stop's among them
            gc.freeze()
            # a thread that waits for the GIL (the stop line's, the loop's) gets it within this, not
            # Python's 5 ms: a request takes it a dozen times, each a wait behind a busy thread (a sweep
            # being checked). The campaigns' worker processes, forked before, keep the default.
            sys.setswitchinterval(SWITCH_INTERVAL_S)
            if self.started:
                port = self.servers[0].sockets[0].getsockname()[1] if self.servers else settings.port
                host = f"[{settings.host}]" if ":" in settings.host else settings.host
                view = app.state.view
                print(f"{PROG}: console and API at http://{host}:{port}/ (API docs: /docs)", flush=True)
                line = getattr(app.state, "stop_line", None)
                if line is not None:
                    print(f"{PROG}: e-stop line at http://{host}:{line.port}{ESTOP_PATH} (POST engages; a "
                          "listener of its own, whatever the API's load)", flush=True)
                print(f"{PROG}: 3D viewer at {view.url}" if view is not None and getattr(view, "url", None)
                      else f"{PROG}: 3D viewer not running", flush=True)

        @contextlib.contextmanager
        def capture_signals(self):
            with super().capture_signals():
                yield
                self._captured_signals.clear()  # a signal ends a graceful shutdown: exit 0, not re-raised

        async def shutdown(self, sockets=None) -> None:
            bus = getattr(app.state, "bus", None)
            if bus is not None:
                bus.close_streams()  # end the event streams, or they would hold the shutdown
            await super().shutdown(sockets)

    server = Server(uvicorn_config(app, settings, log_level))
    server.run()
    return 0 if server.started else 1


def run_from_args(args: argparse.Namespace) -> int:
    logging.basicConfig(level=getattr(logging, args.log_level.upper()), format="%(levelname)s %(name)s: %(message)s")
    from pydantic import ValidationError

    try:
        settings = settings_from_args(args)
    except ValidationError as err:  # one line: the setting's flag, what is wrong, what was given
        e = err.errors()[0]
        name = "--" + "-".join(str(x) for x in e["loc"]).replace("_", "-")
        sys.stderr.write(f"{PROG}: error: {name}: {e['msg']} (given: {e.get('input')!r})\n")
        return 2
    except ValueError as err:
        sys.stderr.write(f"{PROG}: error: {err}\n")
        return 2
    return serve(settings, args.log_level)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m server", description="The Workcell Twin server.")
    configure(p)
    return run_from_args(p.parse_args(argv))
