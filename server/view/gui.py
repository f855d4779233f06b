"""The viewer's side panel: view toggles, camera presets, live status, and the
magnified inset for micrometre errors (a 'target' of the insertions: each peg
axis against the hole's clearance circle, in um), which no cell-scale view can
show.

The panel is shared by every viewer, but what a viewer shows is its own: its
toggles (`Display`) are in its own GUI scope (`client.gui`, inside the shared
View folder) and show or hide the groups for it alone (`client.scene`)."""

from __future__ import annotations

import html
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from server.view.estimates import SIGMA_MAGNIFY
from twin.model import CellModel
from twin.truth import CellTruth


@dataclass
class Gui:
    view: viser.GuiFolderHandle  # each viewer's own toggles go in it (`Display`), before `clear`
    clear: viser.GuiButtonHandle
    camera: viser.GuiButtonGroupHandle
    status: viser.GuiMarkdownHandle
    target: viser.GuiHtmlHandle
    errors: viser.GuiMarkdownHandle


def build_gui(server: viser.ViserServer) -> Gui:
    gui = server.gui
    gui.configure_theme(control_width="small", show_logo=False, show_share_button=False)
    gui.main_panel.dock_right()  # beside the scene, not over it (the console embeds the view small)
    gui.main_panel.minimize()  # collapsed to a strip until opened: the scene gets the whole frame
    with gui.add_folder("View") as view:
        clear = gui.add_button("Clear paths")
        camera = gui.add_button_group("Camera", ("Overview", "Cross-beam", "Fixture", "Bin"))
    with gui.add_folder("Status"):
        status = gui.add_markdown("(no events yet)")
    with gui.add_folder("Last insertion (um)"):
        target = gui.add_html(target_svg([], 25.0, 12.5))
    with gui.add_folder("Errors (um)", expand_by_default=False):
        errors = gui.add_markdown("(nothing localized yet)")
    return Gui(view, clear, camera, status, target, errors)


class Display:
    """One viewer's toggles, in its own GUI scope, and the groups they show: a
    frame of its own at /cell/belief and at /cell/trail (client-scoped: for this
    viewer it shadows the shared one, whose children hang from it), so a
    toggle shows or hides a group for this viewer alone. A rebuild of the
    shared scene leaves them be (viser's scopes are separate)."""

    def __init__(self, client: viser.ClientHandle, gui: Gui):
        self.client = client
        with gui.view:  # a client's elements may nest in a shared folder (not the reverse)
            self.belief = client.gui.add_checkbox(
                "Controller belief", False, order=gui.clear.order - 0.6,
                hint="Ghosts at the reported positions, the drawing's holes, the calibrated beams and the "
                     "localizations of C (blue)")
            self.trails = client.gui.add_checkbox("Tool paths", True, order=gui.clear.order - 0.3,
                                                  hint="Sniffer and peg paths below the beam heads")
        with client.atomic():
            self.groups = {"belief": client.scene.add_frame("/cell/belief", show_axes=False, visible=False),
                           "trail": client.scene.add_frame("/cell/trail", show_axes=False, visible=True)}
        self.belief.on_update(lambda _: setattr(self.groups["belief"], "visible", self.belief.value))
        self.trails.on_update(lambda _: setattr(self.groups["trail"], "visible", self.trails.value))

    def shown(self) -> dict[str, bool]:
        """What this viewer shows of each group."""
        return {name: bool(frame.visible) for name, frame in self.groups.items()}


def camera_presets(model: CellModel, truth: CellTruth) -> dict[str, tuple[tuple, tuple]]:
    """Name -> (camera position, look-at), metres."""
    sc = model.scenario
    sx, sy = sc.platen.size_x_mm * 1e-3, sc.platen.size_y_mm * 1e-3
    c = model.crossing_nom_mm * 1e-3
    h = truth.holes[0].mean(axis=0) * 1e-3
    b = truth.bin_pick[0] * 1e-3
    # every preset looks along +y from the -y side, so that on screen +x runs right and
    # +y away (up), as on the console's jog pads
    return {
        "Overview": ((sx / 2, -0.28, 0.78), (sx / 2, sy / 2 - 0.12, 0.0)),
        "Cross-beam": ((c[0], c[1] - 0.2, 0.15), (c[0], c[1], 0.03)),
        "Fixture": ((h[0], h[1] - 0.08, 0.075), (h[0], h[1], 0.01)),
        "Bin": ((b[0], b[1] - 0.18, 0.15), (b[0], b[1], 0.01)),
    }


def on_camera(gui: Gui, presets: Callable[[], dict], picked: Callable[[str], None] = lambda _: None) -> None:
    """A preset button moves the clicking client's camera; `picked(name)` hears which."""
    @gui.camera.on_click
    def _(event) -> None:
        if event.client is None:
            return
        picked(gui.camera.value)
        pos, look = presets()[gui.camera.value]
        with event.client.atomic():
            event.client.camera.position = pos
            event.client.camera.look_at = look


def target_svg(shots: list[dict], clearance_um: float, margin_um: float, size: int = 240,
               region: np.ndarray | None = None) -> str:
    """An SVG target: the clearance circle (radius clearance / 2) and the margin
    that still inserts (with a chamfer it is larger), each insertion's peg-axis
    miss in um; the last one large (green inserted, red not). `region` (V, 2): a
    prism's, the misses that insert at no angle error, as a polygon per um of
    margin (its corners' miters: scaled by clearance / 2 and by the margin)."""
    half = size / 2
    r_cl = clearance_um / 2
    extent = 1.0 if region is None else float(np.max(np.linalg.norm(region, axis=1)))
    reach = max([r_cl * 1.4 * extent, margin_um * 1.15 * extent]
                + [1.15 * float(np.hypot(s["x_um"], s["y_um"])) for s in shots])
    k = (half - 14) / reach

    def xy(x: float, y: float) -> tuple[float, float]:
        return half + x * k, half - y * k

    def outline(scale: float, attrs: str) -> str:
        if region is None:
            return f'<circle cx="{half}" cy="{half}" r="{scale * k:.2f}" {attrs}/>'
        pts = " ".join(f"{x:.2f},{y:.2f}" for x, y in (xy(*(scale * p)) for p in region))
        return f'<polygon points="{pts}" {attrs}/>'

    parts = [(f'<svg xmlns="http://www.w3.org/2000/svg" width="{size}" height="{size + 34}" '
             f'viewBox="0 0 {size} {size + 34}" style="font:11px sans-serif;background:#fff;border-radius:6px">'),
             f'<line x1="0" y1="{half}" x2="{size}" y2="{half}" stroke="#ddd"/>',
             f'<line x1="{half}" y1="0" x2="{half}" y2="{size}" stroke="#ddd"/>',
             outline(r_cl, 'fill="#eef6ff" stroke="#1f6fd1" stroke-width="1.5"'),
             (f'<text x="{half + r_cl * k * 0.72 + 3:.1f}" y="{half - r_cl * k * 0.72 - 3:.1f}" fill="#1f6fd1">'
             f'clearance {clearance_um:g} um</text>')]
    if abs(margin_um - r_cl) > 1e-6:
        parts.append(outline(margin_um, 'fill="none" stroke="#1f6fd1" stroke-dasharray="4 3"'))
    for s in shots[:-1]:
        x, y = xy(s["x_um"], s["y_um"])
        parts.append(f'<circle cx="{x:.2f}" cy="{y:.2f}" r="2.5" fill="{"#7a9" if s["inserted"] else "#d99"}"/>')
    if shots:
        s = shots[-1]
        x, y = xy(s["x_um"], s["y_um"])
        col = "#18a050" if s["inserted"] else "#d02020"
        parts.append(f'<circle cx="{x:.2f}" cy="{y:.2f}" r="5" fill="{col}" stroke="#000" stroke-width="0.8"/>')
        word = "inserted" if s["inserted"] else "MISSED"
        text = f'hole {s["hole"]}: {np.hypot(s["x_um"], s["y_um"]):.2f} um radial, {word}'
        sub = f'peg axis x {s["x_um"]:+.2f}, y {s["y_um"]:+.2f} um ({len(shots)} shown)'
    else:
        text, sub = "no insertion yet", f"{2 * reach:.0f} um across"
    parts.append(f'<text x="6" y="{size + 14}">{html.escape(text)}</text>')
    parts.append(f'<text x="6" y="{size + 28}" fill="#666">{html.escape(sub)}</text></svg>')
    return "".join(parts)


def status_markdown(t_s: float, pace: float, beams: dict[str, bool], reading: str, holding: str) -> str:
    pace_txt = "instant" if pace == float("inf") else f"x{pace:.3g}"
    beam_txt = " · ".join(f"{b} {'**broken**' if v else 'made'}" for b, v in beams.items())
    return (f"sim time **{t_s:.2f} s** (pace {pace_txt})  \nbeams: {beam_txt}  \n"
            f"sniffer reads: **{reading.replace('_', ' ')}**  \ngripper holds: {holding}")


def errors_markdown(last: dict[str, dict]) -> str:
    """Each estimate's error (um) beside the standard deviation its own fit predicts
    (sigma, radial; '-' where the strategy's fits give none)."""
    rows = []
    for key in sorted(last):
        rep = last[key]
        if "error_um" in rep and isinstance(rep["error_um"], dict):
            e = rep["error_um"]
            sig = f"{rep['sigma_um']['radial']:.2f}" if isinstance(rep.get("sigma_um"), dict) else "-"
            rows.append(f"| {key} | {e['x']:+.2f} | {e['y']:+.2f} | {e['radial']:.2f} | {sig} |")
    if not rows:
        return "(nothing localized yet)"
    return ("| what | x | y | radial | sigma |\n|---|---:|---:|---:|---:|\n" + "\n".join(rows)
            + f"\n\nsigma: from the estimate's own fit (the hole's magenta ellipse: 1 sigma x {SIGMA_MAGNIFY:g})")
