"""Simulated time for running the robot runtime against an in-process ``rhexsim://`` bus.

``SimClock`` is the runtime's ``clock`` and ``sleep`` and the simulated bus's clock at once, so a
test or a benchmark steps the whole robot faster than real time, deterministically.
``PortTime(clock)`` stands in for the ``time`` module of ``hil.serial_handlers.protocol_rhexsim``
(monkeypatch it in) so that the port's reply times are on the same clock.
"""

from __future__ import annotations

import time


class SimClock:
    """Seconds that pass only when ``sleep`` (or an assignment to ``now``) moves them."""

    def __init__(self, start_s: float = 1000.0) -> None:
        self.now = start_s

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


class PortTime:
    """What ``protocol_rhexsim`` uses of ``time`` (``monotonic``, ``sleep``), on a ``SimClock``."""

    def __init__(self, clock: SimClock) -> None:
        self.clock = clock
        self.monotonic = clock

    def sleep(self, seconds: float) -> None:
        # The port waits for a reply that does not come (a silent or rebooting servo): that time
        # passes for the servos too, and in real time for the port's own deadline.
        seconds = min(max(seconds, 0.0), 0.05)
        self.clock.now += seconds
        time.sleep(seconds)
