"""The loop's clock: fixed-rate ticks on absolute deadlines, overruns counted, jitter recorded.

Deadline ``k`` is ``start + k * period``, computed from the start, never from the previous wake-up,
so the rate cannot drift. ``wait`` sleeps until the next deadline (a plain sleep: no busy wait
burning a core). A tick whose work ran past the next deadline is an *overrun*; if it ran past
several, the deadlines already gone are *skipped* (counted) rather than run back to back, so a
stall is followed by ticks on the same grid, not a burst. ``on_sleep`` hears each deadline just
before the sleep towards it (the flight recorder writes only then). Clock and sleep are injected,
so the logic is tested without real time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

JITTER_WINDOW = 2000


class FixedRateTimer:
    def __init__(self, rate_hz: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate must be positive, got {rate_hz!r}")
        self.period_s = 1.0 / rate_hz
        self.rate_hz = rate_hz
        self.clock = clock
        self.sleep = sleep
        self.on_sleep: Callable[[float], None] | None = None
        self.start_s: float | None = None
        self.k = 0
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0
        # Ring buffers (plain lists, so another thread can copy them safely while they are written).
        self._jitter = [0.0] * JITTER_WINDOW
        self._wake = [0.0] * JITTER_WINDOW
        self._n = 0

    def wait(self) -> float:
        """Sleep until the next deadline; returns that deadline (the tick's nominal time, s)."""
        now = self.clock()
        if self.start_s is None:
            self.start_s = now
            deadline = now
        else:
            self.k += 1
            deadline = self.start_s + self.k * self.period_s
            if now > deadline:
                self.overruns += 1
                behind = int(math.floor((now - deadline) / self.period_s))
                if behind > 0:
                    self.skipped += behind
                    self.k += behind
                    deadline = self.start_s + self.k * self.period_s
            else:
                if self.on_sleep is not None:
                    self.on_sleep(deadline)
                self.sleep(deadline - now)
                now = self.clock()
        i = self._n % JITTER_WINDOW
        self._jitter[i] = now - deadline
        self._wake[i] = now
        self._n += 1
        self.ticks += 1
        return deadline

    def restart(self) -> None:
        """Start a fresh grid at the next ``wait`` (after a deliberate pause, e.g. a servo reboot)."""
        self.start_s = None
        self.k = 0

    def jitter_s(self) -> list[float]:
        """Recent wake-up delays after each deadline (s), oldest first."""
        n = min(self._n, JITTER_WINDOW)
        start = self._n - n
        return [self._jitter[(start + j) % JITTER_WINDOW] for j in range(n)]

    def rate_reached_hz(self) -> float:
        """Ticks per second over the recent window (0 until two ticks have run)."""
        n = min(self._n, JITTER_WINDOW)
        if n < 2:
            return 0.0
        last = self._wake[(self._n - 1) % JITTER_WINDOW]
        first = self._wake[(self._n - n) % JITTER_WINDOW]
        return (n - 1) / (last - first) if last > first else 0.0


def percentile(values: list[float], q: float) -> float:
    """The q-quantile (0..1) by nearest rank; 0 for no values."""
    if not values:
        return 0.0
    ordered = sorted(values)
    idx = min(len(ordered) - 1, max(0, int(math.ceil(q * len(ordered))) - 1))
    return ordered[idx]
