"""server.hosting.collector.long_lived: no cyclic collection while a big grid is
built (in any thread), and the grid frozen after, out of every later pass."""

from __future__ import annotations

import gc
import threading

from server.hosting.collector import long_lived


def test_the_collector_is_paused_while_building_and_what_was_built_is_frozen():
    assert gc.isenabled()
    frozen = gc.get_freeze_count()
    inner_done, outer_may_end = threading.Event(), threading.Event()
    seen: list[bool] = []

    def other_build():
        with long_lived():
            seen.append(gc.isenabled())
        inner_done.set()
        outer_may_end.wait(5)

    with long_lived():
        grid = [{"point": i, "settings": {"k": [i]}} for i in range(10_000)]
        t = threading.Thread(target=other_build)
        t.start()
        inner_done.wait(5)
        assert not gc.isenabled()  # the other build ended first: still paused for this one
        outer_may_end.set()
    t.join(5)
    assert seen == [False] and gc.isenabled()
    assert gc.get_freeze_count() >= frozen + 30_000  # the grid's dicts and lists, in the permanent generation
    del grid
