"""twin.listeners: the one fan-out (cell events, the bus's subscribers, the host's reset listeners)."""

from __future__ import annotations

import logging

from twin.listeners import Listeners


def test_each_hears_in_order_a_failing_one_is_logged_and_removal_works(caplog):
    heard: list[tuple[str, int]] = []
    ls: Listeners[int] = Listeners("test")
    remove_a = ls.add(lambda v: heard.append(("a", v)))

    def broken(v):
        raise RuntimeError("listener fault")

    ls.add(broken)
    ls.add(lambda v: heard.append(("c", v)))
    with caplog.at_level(logging.ERROR):
        ls(1)
    assert heard == [("a", 1), ("c", 1)] and "listener fault" in caplog.text and len(ls) == 3
    remove_a()
    remove_a()  # twice is harmless
    ls(2)
    assert heard[-1] == ("c", 2) and ("a", 2) not in heard


def test_a_listener_may_remove_itself_while_called():
    ls: Listeners[str] = Listeners("test")
    calls = []
    remove = None

    def once(v):
        calls.append(v)
        remove()

    remove = ls.add(once)
    ls("x")
    ls("y")
    assert calls == ["x"]
