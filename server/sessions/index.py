"""An index of the recordings of one folder, so that listing thousands of them
does not read every file: each recording's summary is kept in
`recordings/.index.json` with the file's (mtime, size) it was made from, and
made again only when the file changed (the recording being written, a new
one). The index is a cache: deleting it costs one slow listing, never data.

Retention: `prune` deletes the oldest recordings (never the one being written)
until the folder is within a total size and every recording within an age.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from pathlib import Path
from typing import Any

from server.sessions.format import RecordingError, SessionStore, read, summary

log = logging.getLogger("workcell.sessions")
INDEX_NAME = ".index.json"
INDEX_VERSION = 2  # 2: summaries say `damaged_line` and `chained`


class SessionIndex:
    def __init__(self, store: SessionStore):
        self.store = store
        self._lock = threading.Lock()
        self._entries: dict[str, tuple[int, int, dict]] | None = None  # id -> (mtime_ns, size, summary)
        self.reads = 0  # recordings read to (re)make their summary: for tests and the benchmark

    @property
    def path(self) -> Path:
        return self.store.folder / INDEX_NAME

    def _load(self) -> dict[str, tuple[int, int, dict]]:
        if self._entries is None:
            self._entries = {}
            try:
                data = json.loads(self.path.read_text(encoding="utf-8"))
                if data.get("version") == INDEX_VERSION:
                    self._entries = {k: (int(m), int(s), dict(v)) for k, (m, s, v) in data["sessions"].items()}
            except (OSError, ValueError, KeyError, TypeError):
                pass  # no index yet, or a damaged one: it is made again
        return self._entries

    def _save(self) -> None:
        data = {"version": INDEX_VERSION, "sessions": {k: [m, s, v] for k, (m, s, v) in self._entries.items()}}
        tmp = self.path.with_name(INDEX_NAME + f".{os.getpid()}.tmp")
        try:
            tmp.write_text(json.dumps(data, separators=(",", ":")), encoding="utf-8")
            os.replace(tmp, self.path)
        except OSError as err:
            log.warning("cannot write the sessions index %s: %s", self.path, err)

    def summary(self, rec_id: str) -> dict[str, Any]:
        """One recording's summary, from the index while its file is unchanged."""
        with self._lock:
            out, changed = self._one(rec_id)
            if changed:
                self._save()
            return out

    def summaries(self) -> list[dict[str, Any]]:
        """Every recording's summary, oldest first; an unreadable one says why."""
        with self._lock:
            entries = self._load()
            ids = self.store.ids()
            changed = False
            out = []
            for rec_id in ids:
                try:
                    s, c = self._one(rec_id)
                    out.append(s)
                    changed |= c
                except (RecordingError, OSError) as err:
                    out.append({"id": rec_id, "error": str(err)})
            gone = set(entries) - set(ids)
            for k in gone:
                del entries[k]
            if changed or gone:
                self._save()
            return out

    def _one(self, rec_id: str) -> tuple[dict[str, Any], bool]:
        entries = self._load()
        st = self.store.path(rec_id).stat()
        hit = entries.get(rec_id)
        if hit is not None and hit[0] == st.st_mtime_ns and hit[1] == st.st_size:
            return dict(hit[2]), False
        self.reads += 1
        s = summary(read(self.store.path(rec_id)))
        entries[rec_id] = (st.st_mtime_ns, st.st_size, s)
        return dict(s), True

    def forget(self, rec_id: str) -> None:
        with self._lock:
            if self._load().pop(rec_id, None) is not None:
                self._save()


def prune(store: SessionStore, max_bytes: int | None, max_age_s: float | None, keep: str | None) -> list[str]:
    """Delete the oldest recordings (by id, which starts with the time it began)
    until the folder holds at most `max_bytes` and none is older than
    `max_age_s`; never `keep` (the one being written). Returns what went."""
    ids = store.ids()
    sizes = {}
    for rec_id in ids:
        try:
            sizes[rec_id] = store.path(rec_id).stat()
        except OSError:
            continue
    total = sum(s.st_size for s in sizes.values())
    now, gone = time.time(), []
    for rec_id in ids:  # oldest first
        st = sizes.get(rec_id)
        if st is None or rec_id == keep:
            continue
        too_big = max_bytes is not None and total > max_bytes
        too_old = max_age_s is not None and now - st.st_mtime > max_age_s
        if not (too_big or too_old):
            continue
        try:
            store.path(rec_id).unlink()
        except OSError as err:
            log.warning("retention: cannot delete recording %s: %s", rec_id, err)
            continue
        total -= st.st_size
        gone.append(rec_id)
    return gone
