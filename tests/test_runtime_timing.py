"""The loop's fixed-rate timer, on a fake clock: absolute deadlines, overruns, skipped ticks, no drift."""

from __future__ import annotations

import pytest

from firmware_py.runtime.timing import FixedRateTimer, percentile


class FakeTime:
    def __init__(self):
        self.now = 100.0
        self.sleeps = []

    def clock(self):
        return self.now

    def sleep(self, seconds):
        assert seconds >= 0
        self.sleeps.append(seconds)
        self.now += seconds + 0.0001  # the OS wakes a little late


def test_deadlines_are_absolute_so_late_wakeups_do_not_drift():
    t = FakeTime()
    timer = FixedRateTimer(200.0, t.clock, t.sleep)
    deadlines = [timer.wait() for _ in range(1001)]
    assert deadlines[-1] == pytest.approx(100.0 + 1000 * 0.005)
    assert timer.overruns == 0 and timer.skipped == 0
    assert max(timer.jitter_s()) == pytest.approx(0.0001)
    assert timer.rate_reached_hz() == pytest.approx(200.0, rel=1e-3)


def test_a_slow_tick_is_an_overrun_and_a_stall_skips_deadlines_on_the_same_grid():
    t = FakeTime()
    timer = FixedRateTimer(100.0, t.clock, t.sleep)
    timer.wait()
    t.now += 0.012          # work longer than one period
    d = timer.wait()
    assert timer.overruns == 1 and timer.skipped == 0 and d == pytest.approx(100.01)
    t.now += 0.1            # a long stall
    d = timer.wait()
    assert timer.overruns == 2 and timer.skipped >= 9
    assert (d - 100.0) / 0.01 == pytest.approx(round((d - 100.0) / 0.01))
    nxt = timer.wait()
    assert nxt == pytest.approx(d + 0.01)


def test_timer_sleeps_instead_of_spinning():
    t = FakeTime()
    timer = FixedRateTimer(50.0, t.clock, t.sleep)
    for _ in range(10):
        timer.wait()
    assert len(t.sleeps) == 9 and all(s > 0.019 for s in t.sleeps)


def test_percentile_by_nearest_rank():
    values = [float(v) for v in range(1, 101)]
    assert percentile(values, 0.5) == 50.0
    assert percentile(values, 0.99) == 99.0
    assert percentile([], 0.5) == 0.0
