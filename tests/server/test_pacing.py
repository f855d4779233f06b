"""The pacer: instant mode, scaled sleeping, and a stop that lands at once."""

from __future__ import annotations

import threading
import time

import pytest

from server.hosting.pacing import WallPacer
from twin.events import Interrupted


def test_instant_returns_at_once():
    p = WallPacer(None)
    p.begin(0.0)
    t0 = time.monotonic()
    for k in range(1000):
        p.until(k * 10.0)
    assert time.monotonic() - t0 < 0.1


def test_scaled_sleep():
    p = WallPacer(10.0)  # ten simulated seconds per wall second
    p.begin(5.0)
    t0 = time.monotonic()
    p.until(6.0)  # 1 simulated s = 0.1 wall s
    p.until(5.5)  # already shown: no wait
    dt = time.monotonic() - t0
    assert 0.09 <= dt < 0.5


def test_idle_wall_time_is_not_caught_up():
    p = WallPacer(10.0)
    p.begin(0.0)
    time.sleep(0.05)
    p.begin(0.0)
    t0 = time.monotonic()
    p.until(0.5)
    assert time.monotonic() - t0 >= 0.045


def test_stop_interrupts_a_sleep_promptly():
    p = WallPacer(1.0)
    p.begin(100.0)
    threading.Timer(0.1, p.stop, args=("e-stop",)).start()
    t0 = time.monotonic()
    with pytest.raises(Interrupted) as exc:
        p.until(110.0)
    wall = time.monotonic() - t0
    assert wall < 0.4  # the stop landed soon after 0.1 s (not at 10 s)
    assert 100.05 < exc.value.t_s < 100.4
    with pytest.raises(Interrupted) as again:  # every later motion stops where it starts
        p.until(120.0)
    assert again.value.t_s == 100.0
    p.begin(100.0)
    p.time_scale = None
    p.until(130.0)  # cleared by the next command


def test_stop_in_instant_mode_cuts_at_the_last_shown_time():
    p = WallPacer(None)
    p.begin(3.0)
    p.until(4.0)
    p.stop("e-stop")
    with pytest.raises(Interrupted) as exc:
        p.until(9.0)
    assert exc.value.t_s == 4.0
    latch = threading.Event()
    latch.set()
    p.begin(9.0, hold=latch)  # a command that starts during an e-stop keeps the stop
    with pytest.raises(Interrupted):
        p.until(10.0)
