"""Listeners: the one fan-out of the house. A `Listeners` is a list of
callables that `__call__` hands one value to, in order; a listener that raises
is logged and the rest still hear it (a consumer's fault never breaks the cell
or a command); `add` returns a function that removes the listener again.
The interactive cell's event listeners, the event bus's subscribers and the
host's reset and restore listeners are each one."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")
log = logging.getLogger("workcell.listeners")


class Listeners(Generic[T]):
    def __init__(self, what: str):
        self.what = what  # for the log: "event", "reset", ...
        self._items: list[Callable[[T], None]] = []
        self._lock = threading.Lock()

    def add(self, fn: Callable[[T], None]) -> Callable[[], None]:
        with self._lock:
            self._items.append(fn)

        def remove() -> None:
            with self._lock:
                if fn in self._items:
                    self._items.remove(fn)
        return remove

    append = add  # (lists of callbacks were appended to)

    def __call__(self, value: T) -> None:
        with self._lock:
            items = list(self._items)
        for fn in items:
            try:
                fn(value)
            except Exception:
                log.exception("%s listener %r failed", self.what, fn)

    def __len__(self) -> int:
        return len(self._items)
