"""The commands that act on the cell, by name. A `command` event on the bus
carries a name from this table and exactly the keyword arguments its function
takes, so that a recorder can run the same command again:

    COMMANDS[event["command"]].run(host, **event["params"])

Each function runs in the cell's worker thread, one at a time, and returns a
JSON-able report."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from twin.cell import Cell


class CellHost(Protocol):
    """What a command needs of the host (`server.hosting.host.CellHost` is one; this
    module imports nothing of it, so the host may import the table)."""

    cell: Cell
    captured: list[dict]

    def reset_cell(self, scenario: str, seed: int) -> Any: ...


@dataclass(frozen=True)
class Command:
    name: str
    run: Callable[..., dict[str, Any]]
    moves: bool = True  # refused while the e-stop is engaged


def _reset(host: CellHost, scenario: str, seed: int) -> dict:
    host.reset_cell(scenario, seed)
    return {"scenario": scenario, "seed": seed}


def _jog(host: CellHost, module: str, delta_mm: list[float] | None = None,
         target_mm: list[float | None] | None = None, speed_mm_s: float | None = None,
         dtheta_deg: float | None = None, theta_deg: float | None = None) -> dict:
    pose = host.cell.jog(module, delta_mm=delta_mm, target_mm=target_mm, speed_mm_s=speed_mm_s,
                         dtheta_deg=dtheta_deg, theta_deg=theta_deg)
    pose["sensor_events"] = [e for e in host.captured if e.get("type") == "switch"]
    return pose


def _calibrate(host: CellHost, module: str = "gripper", points_per_beam: int | None = None) -> dict:
    return host.cell.calibrate(module, points_per_beam)


def _localize_sniffer(host: CellHost) -> dict:
    return host.cell.localize_sniffer()


def _localize_peg(host: CellHost) -> dict:
    return host.cell.localize_peg()


def _localize_hole(host: CellHost, hole: int, guess_mm: list[float] | None = None) -> dict:
    return host.cell.localize_hole(hole, guess_mm)


def _insert(host: CellHost, hole: int) -> dict:
    return host.cell.insert(hole)


def _pick(host: CellHost) -> dict:
    return host.cell.pick()


def _put_back(host: CellHost) -> dict:
    return host.cell.put_back()


def _recover(host: CellHost, home: bool = False) -> dict:
    return host.cell.recover(home)


COMMANDS: dict[str, Command] = {c.name: c for c in [
    Command("reset", _reset, moves=False),
    Command("jog", _jog),
    Command("calibrate", _calibrate),
    Command("localize_sniffer", _localize_sniffer),
    Command("localize_peg", _localize_peg),
    Command("localize_hole", _localize_hole),
    Command("insert", _insert),
    Command("pick", _pick),
    Command("put_back", _put_back),
    Command("recover", _recover),
]}
