"""Safety pieces of the runtime: latched faults, the battery check, and the stall watchdog.

Stall watchdog (what was chosen and why): a daemon thread checks every quarter of the allowed
stall that the loop has ticked recently. If the loop has not ticked for ``stall_periods`` periods
(100 ms at the defaults), the thread writes zero speeds to every servo itself (one sync write), so
legs do not keep spinning at their last commanded speed while the loop is stuck (a GC pause, a
starved CPU, a hung call). Torque stays on, so the robot keeps its stance; the XL-320 has no
watchdog of its own in wheel mode. When the loop ticks again it sees the trip, counts it and, if
walking, re-enters the gait through the start-up ramp from wherever the legs now are, so it does
not lunge to catch up. The watchdog's write goes through the bus's own lock: if the loop is stuck
*inside* a bus exchange, that exchange ends at the port's reply timeout and the loop's bus-fault
path takes over.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Fault:
    """Why the legs were stopped: ``kind`` (battery, servo, bus, link_watchdog, power), a sentence, when."""

    kind: str
    detail: str
    t_s: float

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "detail": self.detail, "t_s": round(self.t_s, 3)}


class BatteryMonitor:
    """Low-voltage detection per source (the power sensor, the servos), debounced.

    Motor current sags a LiPo's terminal voltage for a few milliseconds at a time; only a voltage
    that stays under the limit for ``debounce_s`` means the battery is flat.
    """

    def __init__(self, min_voltage_v: float, debounce_s: float) -> None:
        self.min_voltage_v = min_voltage_v
        self.debounce_s = debounce_s
        self.latest: dict[str, tuple[float, float]] = {}   # source -> (volts, t_s)
        self._low_since: dict[str, float] = {}

    def update(self, source: str, volts: float, t_s: float) -> str | None:
        """Record a reading; returns a fault sentence once the source has been low long enough."""
        self.latest[source] = (volts, t_s)
        if volts >= self.min_voltage_v:
            self._low_since.pop(source, None)
            return None
        since = self._low_since.setdefault(source, t_s)
        if t_s - since >= self.debounce_s:
            return (f"battery {volts:.2f} V from the {source} is below {self.min_voltage_v:g} V "
                    f"(for {t_s - since:.2f} s)")
        return None

    def low_now(self) -> str | None:
        """A sentence if any source's latest reading is under the limit (to refuse clearing a fault)."""
        for source, (volts, _) in self.latest.items():
            if volts < self.min_voltage_v:
                return f"battery {volts:.2f} V from the {source} is still below {self.min_voltage_v:g} V"
        return None

    def to_dict(self) -> dict[str, Any]:
        volts = [v for v, _ in self.latest.values()]
        return {"min_voltage_v": self.min_voltage_v,
                "voltage_v": min(volts) if volts else None,
                "sources": {s: round(v, 3) for s, (v, _) in self.latest.items()}}


class StallWatchdog:
    """Calls ``stop_legs`` once if ``kick`` has not been called for ``limit_s`` while armed."""

    def __init__(self, limit_s: float, stop_legs: Callable[[], None], clock: Callable[[], float] = time.monotonic,
                 log: Callable[[str], None] | None = None) -> None:
        self.limit_s = limit_s
        self.stop_legs = stop_legs
        self.clock = clock
        self.log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.trips = 0
        self._last_kick = clock()
        self._armed = False
        self._tripped = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def kick(self, now: float) -> None:
        self._last_kick = now

    def arm(self, armed: bool) -> None:
        """Watch only while legs may be moving (walk, stand); disarmed in stop and during maintenance."""
        self._last_kick = self.clock()
        self._armed = armed

    def consume_trip(self) -> bool:
        """Whether the watchdog fired since the last call (the loop then recovers)."""
        if self._tripped:
            self._tripped = False
            return True
        return False

    def check(self) -> bool:
        """One check (the thread's body; callable directly in tests). True if it fired now."""
        if not self._armed or self._tripped:
            return False
        stalled = self.clock() - self._last_kick
        if stalled < self.limit_s:
            return False
        self._tripped = True
        self.trips += 1
        try:
            self.stop_legs()
            self.log(f"watchdog: control loop stalled for {stalled * 1000:.0f} ms; all speeds set to zero")
        except Exception as exc:  # noqa: BLE001 - the watchdog must survive a broken bus
            self.log(f"watchdog: control loop stalled and zero speeds could not be written: {exc}")
        return True

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="stall-watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)

    def _run(self) -> None:
        interval = max(0.001, self.limit_s / 4.0)
        while not self._stop.wait(interval):
            self.check()
