"""The recorder: a synchronous subscriber of the event bus that appends every
event to the current session's recording as it happens (one JSON line, flushed
per event; see `twin.recording` for the format).

Each reset of the cell starts a new recording, whose header carries the new
cell's scenario (all of it) and seed. The `command` event of a reset and the
`reset` event itself open the new recording; if the reset fails (unknown
scenario), its command and error stay in the current one. Old recordings are
kept until deleted.

The stream carries everything a playback needs (the grasp offset of the held
part comes in `grasp` events), so the recorder reads nothing of the live cell
but its scenario and seed at a reset. `replay --verify` re-records a re-run
with this same class.

Wiring (in the app's lifespan, before the first reset):

    recorder = Recorder(settings.data_dir / "recordings")
    recorder.attach(bus, host)
    ...
    recorder.close()
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any

from server.errors import SessionInUse
from server.sessions.format import RecordingWriter, SessionStore, make_header, new_id
from server.sessions.index import SessionIndex, prune

log = logging.getLogger("workcell.recorder")


class Recorder:
    def __init__(self, folder: str | Path, max_bytes: int | None = None, max_age_s: float | None = None):
        """`max_bytes`, `max_age_s`: retention; at each new recording the oldest go
        until the folder is within both (None: no limit)."""
        self.store = SessionStore(folder)
        self.index = SessionIndex(self.store)
        self.max_bytes, self.max_age_s = max_bytes, max_age_s
        self._lock = threading.RLock()
        self._writer: RecordingWriter | None = None
        self._held: list[dict] | None = None  # a reset's `command` event, and what came after it
        self._pending: list[dict] | None = None  # a new session's first events, until its cell is known
        self._host: Any = None
        self._unsubscribe = None
        self.failed: str | None = None  # why the last write failed, if it did

    @property
    def folder(self) -> Path:
        return self.store.folder

    @property
    def current_id(self) -> str | None:
        w = self._writer
        return None if w is None or w.closed else w.header["id"]

    @property
    def current_path(self) -> Path | None:
        w = self._writer
        return None if w is None or w.closed else w.path

    def attach(self, bus, host) -> None:
        """Record `bus` from now on; `host.on_reset` tells when a new cell exists."""
        self._host = host
        self._unsubscribe = bus.subscribe(self.on_event)
        host.on_reset.append(self.on_reset)

    # ---- the bus side (the publisher's thread, under the bus lock) -------------------------------------
    def on_event(self, ev: dict) -> None:
        with self._lock:
            kind = ev.get("type")
            if kind == "command" and ev.get("command") == "reset" and self._pending is None:
                self._release_held()
                self._held = [ev]
                return
            if kind == "reset":
                self._start_pending(ev)
                return
            if self._pending is not None:
                self._pending.append(ev)
                return
            if self._held is not None:
                self._held.append(ev)
                if kind in ("error", "command_result") and ev.get("command_id") == self._held[0].get("command_id"):
                    self._release_held()  # the reset ended without a new cell: all of it was this session's
                return
            self._record(ev)

    def _start_pending(self, reset_ev: dict) -> None:
        first: list[dict] = []
        if self._held is not None:
            cmd, *others = self._held
            for e in others:  # they happened before the new cell existed
                self._record(e)
            # the command that made the new cell opens its recording, on the new cell's clock
            # (its own time is the old cell's; kept as `prev_cell_t_s`)
            first.append({**cmd, "t_s": reset_ev.get("t_s", 0.0), "prev_cell_t_s": cmd.get("t_s")})
            self._held = None
        self._pending = first + [reset_ev]

    def _release_held(self) -> None:
        held, self._held = self._held, None
        for e in held or []:
            self._record(e)

    def _record(self, ev: dict) -> None:
        w = self._writer
        if w is None or w.closed:
            return
        try:
            w.append(ev)
        except (OSError, ValueError) as err:
            if self.failed is None:
                log.error("recording %s: cannot write (%s); this session is no longer recorded", w.path, err)
            self.failed = str(err)

    # ---- the host side (after a reset made a new cell) ---------------------------------------------------
    def on_reset(self, cell) -> None:
        with self._lock:
            if self._pending is None:
                return  # the same cell again (rolled back after a fault): the same session goes on
            pending, self._pending = self._pending, None
            name = getattr(self._host, "scenario_name", None) or cell.scenario.scenario.name
            rec_id = new_id()
            header = make_header(cell.scenario, cell.seed, name, rec_id)
            self._close_writer("reset")
            try:
                self._writer = RecordingWriter(self.store.new_path(rec_id), header)
                self.failed = None
            except OSError as err:
                log.error("cannot start a recording in %s: %s", self.folder, err)
                self.failed = str(err)
                self._writer = None
                return
            for e in pending:
                self._record(e)
            if self.max_bytes is not None or self.max_age_s is not None:
                for gone in prune(self.store, self.max_bytes, self.max_age_s, keep=rec_id):
                    log.info("retention: deleted recording %s", gone)
                    self.index.forget(gone)

    def _close_writer(self, reason: str) -> None:
        if self._writer is not None:
            try:
                self._writer.close(reason)
            except OSError as err:
                log.error("closing recording %s failed: %s", self._writer.path, err)

    def close(self, reason: str = "shutdown") -> None:
        """Stop recording: end the current recording cleanly."""
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        with self._lock:
            self._release_held()
            self._close_writer(reason)

    # ---- the store ---------------------------------------------------------------------------------------
    def delete(self, rec_id: str) -> None:
        with self._lock:
            path = self.store.path(rec_id)  # 404 first
            if self.current_path is not None and path.resolve() == self.current_path.resolve():
                raise SessionInUse(f"session {rec_id} is being recorded now; reset the cell to end it, "
                                   "then delete it")
            path.unlink()
            self.index.forget(rec_id)
