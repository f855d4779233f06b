"""Playback: one recorded session at a time, replayed into a 3D view of its own,
never touching the live cell.

    pb = Playback(store, viewer=True)
    pb.load("20250101-120000.000-abc123", speed=2.0, start_s=10.0)   # playing
    pb.pause(); pb.seek(31.5); pb.step(); pb.set_speed(0.125); pb.set_loop(True); pb.resume()
    pb.state()        # playhead, status, and the recorded state there (server.playstate)
    pb.stop(); pb.close()

The playhead advances with the wall clock times the speed (1/8 to 8) while
playing; at the end it stops there ("ended"), or starts again with `loop`. A
frame thread (`fps`) draws the view while playing; a seek or a step draws at
once. Everything shown is derived from the recorded events (`playstate`), and
the view is fed them (`playback_view`). Without a viewer (`viewer=False`, or
viser failing to start) the playhead and the state work the same.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from server.errors import NoPlayback
from server.sessions.format import SessionStore
from server.sessions.playback_view import PlaybackScene
from server.sessions.playstate import Timeline

log = logging.getLogger("workcell.playback")
SPEED_MIN, SPEED_MAX = 0.125, 8.0
#: after a seek, a step or a pause, frames go on this long (wall s): the viewer's panel updates at 4 Hz
SETTLE_S = 0.6


def check_speed(speed: float) -> float:
    speed = float(speed)
    if not SPEED_MIN <= speed <= SPEED_MAX:
        raise ValueError(f"speed {speed:g} is outside 1/8 to 8")
    return speed


class Playback:
    def __init__(self, store: SessionStore, *, viewer: bool = True, host: str = "127.0.0.1", port: int = 0,
                 fps: float = 20.0, clock: Callable[[], float] = time.monotonic, animate: bool = True,
                 door=None):
        """`door`: who may connect to the playback's viewer (a `server.view.door.ViewerDoor`,
        the live view's; None: the viewer's own default)."""
        self.store = store
        self.viewer, self.host, self.port, self.door = viewer, host, port, door
        self.fps, self._wall, self.animate = fps, clock, animate
        self._lock = threading.RLock()
        self.session: str | None = None
        self.tl: Timeline | None = None
        self.scene: PlaybackScene | None = None
        self.view_error: str | None = None
        self.speed, self.loop, self.playing = 1.0, False, False
        self.ended = False
        self._anchor = (0.0, 0.0)  # (wall, playhead) the playhead advances from while playing
        self._settle = 0.0  # draw until this wall time even when paused
        self._t = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ---- the playhead ---------------------------------------------------------------------------
    def _need(self) -> Timeline:
        if self.tl is None:
            raise NoPlayback("no recording is loaded: POST /api/playback {\"session\": ID} first")
        return self.tl

    def playhead(self, wall: float | None = None) -> float:
        """The playhead now (advancing while playing; wrapping with loop)."""
        with self._lock:
            if self.tl is None:
                return 0.0
            if not self.playing:
                return self._t
            wall = self._wall() if wall is None else wall
            w0, t0 = self._anchor
            t = t0 + (wall - w0) * self.speed
            dur = self.tl.duration_s
            if t >= dur:
                if self.loop and dur > 0:
                    t = t % dur
                    self._anchor = (wall, t)
                else:
                    t, self.playing, self.ended = dur, False, True
            self._t = t
            return t

    def _set(self, t: float) -> None:
        self._t = self.tl.clamp(t)
        self._anchor = (self._wall(), self._t)
        self.ended = False

    # ---- controls -------------------------------------------------------------------------------------
    def load(self, session: str, speed: float = 1.0, start_s: float = 0.0, loop: bool = False,
             play: bool = True) -> dict[str, Any]:
        speed = check_speed(speed)
        rec = self.store.read(session)  # 404 / 422 before anything changes
        tl = Timeline(rec)
        if not 0 <= start_s <= tl.duration_s + 1e-9:
            raise ValueError(f"start_s {start_s:g} is outside the recording (0 to {tl.duration_s:.3f} s)")
        with self._lock:
            self._close_scene()
            self.session, self.tl, self.speed, self.loop = session, tl, speed, loop
            self._set(start_s)
            self.playing = play
            self._open_scene()
            self._draw(jump=True)
            self._set(start_s)  # the clock starts once the view shows the start
        self._start_thread()
        return self.state()

    def pause(self) -> dict:
        with self._lock:
            self._need()
            self._t = self.playhead()
            self.playing = False
            self._draw()
        return self.state()

    def resume(self) -> dict:
        with self._lock:
            tl = self._need()
            if self.ended or self._t >= tl.duration_s:
                self._set(0.0)  # play again from the start
            else:
                self._set(self._t)
            self.playing = True
        return self.state()

    def seek(self, t_s: float) -> dict:
        with self._lock:
            tl = self._need()
            if not -1e-9 <= t_s <= tl.duration_s + 1e-9:
                raise ValueError(f"t_s {t_s:g} is outside the recording (0 to {tl.duration_s:.3f} s)")
            self._set(t_s)
            self._draw(jump=True)
        return self.state()

    def step(self, direction: int = 1) -> dict:
        """Pause at the next (or, direction -1, the previous) event."""
        with self._lock:
            tl = self._need()
            t = self.playhead()
            target = tl.next_time(t) if direction >= 0 else tl.prev_time(t)
            self.playing = False
            self._set(t if target is None else target)
            self._draw(jump=True)
        return self.state()

    def set_speed(self, speed: float) -> dict:
        speed = check_speed(speed)
        with self._lock:
            self._need()
            t = self.playhead()
            self.speed = speed
            self._set(t)
            if self.scene is not None:
                self.scene.set_speed(speed)
        return self.state()

    def set_loop(self, loop: bool) -> dict:
        with self._lock:
            self._need()
            self.loop = bool(loop)
        return self.state()

    def stop(self) -> dict:
        with self._lock:
            self._need()
            self._close_scene()
            self.session, self.tl, self.playing, self.ended, self._t = None, None, False, False, 0.0
        return self.state()

    # ---- what is shown ---------------------------------------------------------------------------------
    @property
    def status(self) -> str:
        if self.tl is None:
            return "stopped"
        self.playhead()
        return "playing" if self.playing else ("ended" if self.ended else "paused")

    def state(self, detail: bool = True) -> dict[str, Any]:
        with self._lock:
            t = self.playhead()
            out: dict[str, Any] = {"session": self.session, "status": self.status, "t_s": round(t, 6),
                                   "speed": self.speed, "loop": self.loop,
                                   "duration_s": round(self.tl.duration_s, 6) if self.tl else None,
                                   "viewer_url": self.scene.url if self.scene else None,
                                   "viewer_error": self.view_error}
            if self.tl is not None and detail:
                out["at"] = self.tl.state_at(t)
            return out

    def timeline(self) -> dict[str, Any]:
        with self._lock:
            tl = self._need()
            return {"session": self.session, "duration_s": round(tl.duration_s, 6), "event_count": len(tl.events),
                    "markers": tl.markers(), "lanes": tl.lanes(), "cut": tl.rec.cut}

    # ---- the view -------------------------------------------------------------------------------------
    def _open_scene(self) -> None:
        if not self.viewer:
            return
        try:
            self.scene = PlaybackScene(self.tl, self.host, self.port, self.speed, door=self.door)
            self.scene.rebuild()
            self.view_error = None
        except Exception as err:
            log.exception("the playback viewer did not start: playing back without it")
            self.scene, self.view_error = None, str(err)

    def _close_scene(self) -> None:
        if self.scene is not None:
            self.scene.close()
            self.scene = None

    def _draw(self, jump: bool | None = None) -> None:
        if self.scene is None:
            return
        try:
            self.scene.show(self._t, jump=jump)
        except Exception:
            log.exception("playback frame failed")
        if not self.playing:  # a few more frames after a control, so throttled panels catch up
            self._settle = self._wall() + SETTLE_S

    def tick(self, wall: float | None = None) -> float:
        """Advance and draw one frame (the frame thread; tests call it)."""
        with self._lock:
            was = self._t
            t = self.playhead(wall)
            settling = self._wall() < self._settle
            if self.tl is not None and (self.playing or t != was or settling):
                if self.scene is not None:
                    try:
                        self.scene.show(t, jump=t < was)
                    except Exception:
                        log.exception("playback frame failed")
            return t

    def _start_thread(self) -> None:
        if not self.animate or (self._thread is not None and self._thread.is_alive()):
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="workcell-playback", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = 1.0 / self.fps
        while not self._stop.wait(period):
            try:
                self.tick()
            except Exception:
                log.exception("playback tick failed")

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            self._close_scene()
