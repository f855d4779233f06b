"""The event bus: every event the cell and the server produce, in one ordered
stream with a sequence number.

`publish(event)` is thread-safe; it stamps `seq` (1, 2, ...), keeps a bounded
history, calls the synchronous subscribers (the viewer, the recorder) and puts
the event on each streaming client's own queue, all under one lock, so every
consumer sees the same order and a connected client loses nothing. A client
that reconnects asks for `since=seq` and gets the rest from the history."""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from collections import OrderedDict, deque
from collections.abc import AsyncIterator, Callable
from typing import Any

from server.hosting.jsonable import jsonable
from twin.listeners import Listeners

log = logging.getLogger("workcell.bus")
Event = dict[str, Any]

#: a client whose queue grows past this many events is dropped (it may reconnect with `since`)
CLIENT_QUEUE_MAX = 100_000
#: the JSON of this many recent events is kept (`json_of`): clients that lag further make their own
JSON_KEPT = 4096
_CLOSE = object()


class _Client:
    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop
        self.queue: asyncio.Queue = asyncio.Queue()
        self.pending = 0  # put but not yet taken (counted on the publishing side)
        self.dropped = False

    def put(self, item) -> None:
        _deliver(self.loop, [self], item)


def _deliver(loop: asyncio.AbstractEventLoop, clients: list[_Client], item) -> None:
    """Put `item` on each client's queue, in their loop's thread: one wake-up of the
    loop for all of them (a thousand streams cost the publisher one call, not a
    thousand, each of which could wait for the GIL)."""
    def put_all():
        for c in clients:
            c.queue.put_nowait(item)
    try:
        loop.call_soon_threadsafe(put_all)
    except RuntimeError:  # the loop is closed: its clients are gone
        for c in clients:
            c.dropped = True


class EventBus:
    def __init__(self, history: int = 20_000):
        self._lock = threading.RLock()
        self._history: deque[Event] = deque(maxlen=history)
        self._seq = 0
        self._subscribers: Listeners[Event] = Listeners("event bus")
        self._clients: set[_Client] = set()
        self._closed = False
        self._json: OrderedDict[int, str] = OrderedDict()  # seq -> the event's JSON (`json_of`)

    @property
    def last_seq(self) -> int:
        return self._seq

    def publish(self, event: Event) -> Event:
        """Stamp, record and deliver one event; returns the stamped copy."""
        ev = jsonable(event)
        with self._lock:
            self._seq += 1
            ev["seq"] = self._seq
            self._history.append(ev)
            self._subscribers(ev)  # a consumer's fault never breaks a command
            by_loop: dict[asyncio.AbstractEventLoop, list[_Client]] = {}
            for c in list(self._clients):
                if c.pending >= CLIENT_QUEUE_MAX:
                    c.dropped = True
                    self._clients.discard(c)
                    c.put(_CLOSE)
                    continue
                c.pending += 1
                by_loop.setdefault(c.loop, []).append(c)
            for loop, clients in by_loop.items():
                _deliver(loop, clients, ev)
        return ev

    def json_of(self, ev: Event) -> str:
        """The event's compact JSON, made once however many clients stream it."""
        seq = ev["seq"]
        with self._lock:
            text = self._json.get(seq)
        if text is None:
            text = json.dumps(ev, separators=(",", ":"))
            with self._lock:
                self._json[seq] = text
                while len(self._json) > JSON_KEPT:
                    self._json.popitem(last=False)
        return text

    def subscribe(self, callback: Callable[[Event], None]) -> Callable[[], None]:
        """A synchronous consumer, called for every later event (in the publisher's
        thread). Returns a function that unsubscribes it."""
        return self._subscribers.add(callback)

    def history(self, since: int = 0, limit: int | None = None) -> list[Event]:
        with self._lock:
            out = [e for e in self._history if e["seq"] > since]
        return out if limit is None else out[:limit]

    def oldest_seq(self) -> int:
        with self._lock:
            return self._history[0]["seq"] if self._history else self._seq + 1

    async def stream(self, since: int | None = None) -> AsyncIterator[Event | None]:
        """Events after `since` (from the history), then every new one, in order.
        Yields None when the caller should send a keep-alive; ends when the bus
        closes or the client fell too far behind."""
        client = _Client(asyncio.get_running_loop())
        with self._lock:
            if self._closed:
                return
            backlog = self.history(since) if since is not None else []
            self._clients.add(client)
        try:
            for ev in backlog:
                yield ev
            while True:
                try:
                    item = await asyncio.wait_for(client.queue.get(), timeout=15.0)
                except TimeoutError:
                    yield None
                    continue
                with self._lock:
                    client.pending -= 1
                if item is _CLOSE:
                    return
                yield item
        finally:
            with self._lock:
                self._clients.discard(client)

    def close_streams(self) -> None:
        """End every streaming client (at shutdown, so the server can stop)."""
        with self._lock:
            self._closed = True
            for c in list(self._clients):
                c.put(_CLOSE)
            self._clients.clear()

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._clients)
