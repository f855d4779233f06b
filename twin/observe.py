"""What the cell looks like, from its event stream alone: the one fold of the
stream (as Foxglove panels and rosbag players rebuild the state at t from the
messages). The live 3D view, the playback view and state, and the MCAP export
all fold events with `Look.apply`, so they cannot disagree; none of them reads
the live cell behind the stream. Pure: no viser, no web, no numpy state.

    look = Look.from_snapshot(cell.snapshot())
    for ev in events_in_time_order:
        look.apply(ev)
    look.beams(), look.sniffer_reading(model, z_sniffer_module), look.holding
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .model import BEAMS, CellModel

TOOLS = ("gripper", "sniffer")


def estimate_key(ev: dict) -> str:
    """Where an estimate is kept: its `what`, or "hole N"."""
    what = ev.get("what")
    return f"hole {ev.get('hole')}" if what == "hole" else str(what)


@dataclass
class Look:
    """The cell as its events show it. `holding` and `grasp_mm` are the truth
    (the events carry it, for the viewers); `believed` is the controller's."""

    blocked: dict[tuple[str, str], bool] = field(default_factory=lambda: {(t, b): False for t in TOOLS
                                                                           for b in BEAMS})
    reading: str = "surface"  # the sniffer's last switch ("hole" / "surface"), at its standoff
    holding: str = "none"
    believed: str = "none"
    grasp_mm: list[float] = field(default_factory=lambda: [0.0, 0.0])
    part_deg: float = 0.0  # a held prism's true orientation, deg
    pegs_left: int = 0
    filled: set[int] = field(default_factory=set)
    estimates: dict[str, dict] = field(default_factory=dict)
    insertions: list[dict] = field(default_factory=list)  # the cycle reports (`insertion_result`)
    last_insertion: dict | None = None  # the last outcome at a hole (`insertion`)
    estop: bool = False

    @classmethod
    def from_snapshot(cls, snap: dict[str, Any]) -> Look:
        """The look of a cell's snapshot (`twin.cell.Cell.snapshot`): a beam broken
        in it is taken as broken by the gripper (the snapshot does not say by whom)."""
        parts = snap["parts"]
        look = cls(reading="hole" if snap.get("sniffer_reading") == "hole" else "surface",
                   holding=parts.get("holding_true", parts["holding"]), believed=parts["holding"],
                   grasp_mm=[float(parts.get("grasp_true_mm", {}).get(k, 0.0)) for k in ("x_mm", "y_mm")],
                   part_deg=float(parts.get("part_true_deg", 0.0)),
                   pegs_left=int(parts["pegs_left"]),
                   filled={int(h["hole"]) for h in snap.get("holes", []) if h.get("filled")})
        for b in BEAMS:
            look.blocked[("gripper", b)] = bool(snap["beams"][b]["broken"])
        for key, rep in (snap.get("estimates") or {}).items():
            if key != "insertion":
                rep = {**rep, "what": rep.get("what") or key}
                look.estimates[estimate_key(rep)] = rep
        return look

    # ---- the fold ------------------------------------------------------------------------------
    def apply(self, ev: dict) -> None:
        """Fold one event in (events in time order)."""
        k = ev.get("type")
        if k == "switch":
            if ev.get("sensor") == "sniffer":
                self.reading = "hole" if ev.get("state") == "hole" else "surface"
            elif ev.get("beam") in BEAMS:
                self.blocked[(ev.get("tool", "gripper"), ev["beam"])] = ev.get("state") == "broken"
        elif k == "grasp":
            self.holding, self.believed = ev["holding"], ev["believed"]
            self.grasp_mm = [float(v) for v in ev["grasp_mm"]]
            if ev.get("part_deg") is not None:
                self.part_deg = float(ev["part_deg"])
            self.pegs_left = int(ev["pegs_left"])
        elif k == "insertion":
            self.last_insertion = ev
            if ev.get("inserted"):
                self.filled.add(int(ev["hole"]))
        elif k == "insertion_result":
            o = ev.get("outcome") or {}
            self.insertions.append({"t_s": ev.get("t_s"), "hole": ev.get("hole"), "inserted": o.get("inserted"),
                                    "attempted": o.get("attempted"), "declined": o.get("declined"),
                                    "radial_error_um": o.get("radial_error_um"), "cycle_s": ev.get("cycle_s")})
        elif k == "estimate":
            self.estimates[estimate_key(ev)] = {a: b for a, b in ev.items() if a != "seq"}
        elif k == "estop":
            self.estop = bool(ev.get("engaged"))
        elif k == "reset":
            self.estop = False

    # ---- questions -----------------------------------------------------------------------------
    def beams(self) -> dict[str, bool]:
        """Each beam: broken by any tool."""
        return {b: any(self.blocked[(t, b)] for t in TOOLS) for b in BEAMS}

    def sniffer_reading(self, model: CellModel, z_module: float) -> str:
        """What the sniffer reads with its module's tool at height z_module: its last
        switch at its standoff, "out_of_range" elsewhere (the executor's own rule)."""
        return self.reading if bool(model.sniffer_in_range(z_module)) else "out_of_range"
