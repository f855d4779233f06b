"""The event bus: seq stamps, bounded history, subscribers, lossless streams."""

from __future__ import annotations

import asyncio
import threading

import numpy as np
import pytest

from server.hosting.bus import EventBus

pytestmark = pytest.mark.anyio


def test_seq_history_and_json_values():
    bus = EventBus(history=3)
    for i in range(5):
        bus.publish({"type": "x", "t_s": float(i), "v": np.float64(np.nan), "n": np.int64(i)})
    h = bus.history()
    assert [e["seq"] for e in h] == [3, 4, 5]
    assert h[0]["v"] is None and h[0]["n"] == 2 and type(h[0]["n"]) is int
    assert bus.history(since=4) == [h[2]]
    assert bus.oldest_seq() == 3 and bus.last_seq == 5
    assert [e["seq"] for e in bus.history(since=0, limit=2)] == [3, 4]


def test_subscribers_and_a_failing_one(caplog):
    bus = EventBus()
    seen = []
    unsubscribe = bus.subscribe(seen.append)

    def broken(ev):
        raise RuntimeError("viewer fault")
    bus.subscribe(broken)
    ev = bus.publish({"type": "a", "t_s": 0.0})
    assert seen == [ev] and ev["seq"] == 1
    assert "viewer fault" in caplog.text
    unsubscribe()
    bus.publish({"type": "b", "t_s": 0.0})
    assert len(seen) == 1


async def test_stream_replays_then_follows():
    bus = EventBus()
    for i in range(3):
        bus.publish({"type": "old", "t_s": 0.0, "i": i})
    got = []

    async def consume():
        async for ev in bus.stream(since=1):
            got.append(ev)
            if len(got) == 4:
                return
    task = asyncio.create_task(consume())
    await asyncio.sleep(0.01)
    bus.publish({"type": "new", "t_s": 0.0})
    bus.publish({"type": "new", "t_s": 0.0})
    await asyncio.wait_for(task, 2)
    assert [e["seq"] for e in got] == [2, 3, 4, 5]
    assert bus.clients == 0


async def test_no_event_lost_under_concurrent_publishers():
    bus = EventBus(history=100)  # smaller than the burst: a connected client still gets all
    n_threads, per = 4, 2000
    got = []
    ready = asyncio.Event()

    async def consume():
        agen = bus.stream()
        first = asyncio.ensure_future(agen.__anext__())
        await asyncio.sleep(0)
        ready.set()
        got.append(await first)
        async for ev in agen:
            got.append(ev)
            if len(got) == n_threads * per:
                return
    task = asyncio.create_task(consume())
    await ready.wait()
    await asyncio.sleep(0.01)

    def burst(k):
        for i in range(per):
            bus.publish({"type": "burst", "t_s": 0.0, "thread": k, "i": i})
    threads = [threading.Thread(target=burst, args=(k,)) for k in range(n_threads)]
    for t in threads:
        t.start()
    await asyncio.to_thread(lambda: [t.join() for t in threads])
    await asyncio.wait_for(task, 10)
    assert [e["seq"] for e in got] == list(range(1, n_threads * per + 1))
    for k in range(n_threads):  # each publisher's own order is kept
        assert [e["i"] for e in got if e["thread"] == k] == list(range(per))


async def test_close_streams_ends_clients():
    bus = EventBus()

    async def consume():
        return [ev async for ev in bus.stream()]
    task = asyncio.create_task(consume())
    await asyncio.sleep(0.01)
    bus.publish({"type": "a", "t_s": 0.0})
    await asyncio.sleep(0.01)
    bus.close_streams()
    assert [e["type"] for e in await asyncio.wait_for(task, 2)] == ["a"]
