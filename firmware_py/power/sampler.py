"""Fixed-rate power sampling with energy accounting and trials.

``PowerSampler`` reads a sensor on a fixed grid of ticks of a monotonic clock, in its own thread
(``start``/``stop``), or one sample per ``sample_once`` call so the arithmetic can be tested with
an injected clock and no threads. Energy, charge and volt-seconds are integrated by the trapezoid
rule over the times the samples were taken, so a late or missed sample bends the estimate as
little as possible.

Bookkeeping, all in ``PowerSummary``:

- ``missed``: ticks of the grid with no attempt at all (the thread was late by a whole period).
- ``lost_samples``: attempts that gave no reading: a chip reset (``resets``) or a bus error
  (``errors``). The trapezoid bridges the gap from the last good reading to the next one;
  ``lost_s`` is the total time so bridged.
- ``stale``: readings without a new conversion (the chip was slower than the sampler).
- ``overflows``: readings the chip flagged as beyond its range (clipped: the energy is a floor).

A trial is a window of the running totals: ``start_trial()`` and ``stop_trial()`` take the
integrals at those instants (holding the last reading's value since it was taken) and return the
difference.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from firmware_py.errors import PowerSensorError
from firmware_py.power.calibration import RATE_MARGIN
from firmware_py.power.errors import PowerSamplerError, SensorResetError
from firmware_py.power.ina import DEFAULT_RATE_HZ, PowerReading

DEFAULT_MAX_FAILURES = 50
# Tick numbers are computed from float times; this keeps a sample taken exactly on a tick in it.
_TICK_EPSILON = 1e-6


class PowerSensor(Protocol):
    """What the sampler needs of a sensor; ``configure_for_rate(rate_hz) -> cycle_s`` is optional."""

    def read(self) -> PowerReading: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class PowerSummary:
    """Energy and bookkeeping over a window: a trial, or everything since the sampler started."""

    duration_s: float
    energy_j: float
    charge_c: float
    volt_seconds: float
    samples: int
    attempts: int
    missed: int
    stale: int
    overflows: int
    resets: int
    errors: int
    lost_samples: int
    lost_s: float
    peak_power_w: float
    rate_hz: float

    @property
    def mean_power_w(self) -> float:
        return self.energy_j / self.duration_s if self.duration_s > 0 else 0.0

    @property
    def mean_current_a(self) -> float:
        return self.charge_c / self.duration_s if self.duration_s > 0 else 0.0

    @property
    def mean_voltage_v(self) -> float:
        return self.volt_seconds / self.duration_s if self.duration_s > 0 else 0.0

    def efficiency_m_per_j(self, distance_m: float) -> float:
        """Distance travelled per joule spent in this window."""
        if not (isinstance(distance_m, int | float) and math.isfinite(distance_m)):
            raise ValueError(f"distance_m must be a finite number, not {distance_m!r}")
        if self.energy_j <= 0:
            raise PowerSamplerError(f"no energy was measured in this window ({self.energy_j:g} J over "
                                    f"{self.duration_s:g} s), so efficiency is undefined")
        return distance_m / self.energy_j

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out.update(mean_power_w=self.mean_power_w, mean_current_a=self.mean_current_a,
                   mean_voltage_v=self.mean_voltage_v)
        return out


@dataclass
class _Totals:
    energy_j: float = 0.0
    charge_c: float = 0.0
    volt_seconds: float = 0.0
    covered_s: float = 0.0
    samples: int = 0
    attempts: int = 0
    missed: int = 0
    stale: int = 0
    overflows: int = 0
    resets: int = 0
    errors: int = 0
    lost_samples: int = 0
    lost_s: float = 0.0
    peak_power_w: float = field(default=-math.inf)


@dataclass
class _Trial:
    start_s: float
    base: _Totals
    peak_power_w: float = -math.inf
    # Started before any reading: the first reading is held back to the start.
    backfill: bool = False


class PowerSampler:
    """Sample ``sensor`` at ``rate_hz`` (capped by the chip's conversion time) and integrate energy.

    ``clock`` is the time base (monotonic seconds); the thread waits in real time, so a fake clock
    is for ``sample_once`` only. If the sensor has ``configure_for_rate`` it is asked for the
    least noisy conversion that fits the period, and ``rate_hz`` becomes at most what that allows.
    """

    def __init__(self, sensor: PowerSensor, rate_hz: float = DEFAULT_RATE_HZ,
                 clock: Callable[[], float] = time.monotonic, *, configure: bool = True,
                 max_failures: int = DEFAULT_MAX_FAILURES) -> None:
        if not (isinstance(rate_hz, int | float) and math.isfinite(rate_hz) and rate_hz > 0):
            raise PowerSamplerError(f"rate_hz must be a positive finite number, not {rate_hz!r}")
        self.sensor = sensor
        self.clock = clock
        self.requested_rate_hz = float(rate_hz)
        self.conversion_cycle_s: float | None = None
        configure_for_rate = getattr(sensor, "configure_for_rate", None)
        if configure and configure_for_rate is not None:
            self.conversion_cycle_s = float(configure_for_rate(rate_hz))
        rate = float(rate_hz)
        if self.conversion_cycle_s:
            rate = min(rate, RATE_MARGIN / self.conversion_cycle_s)
        self.rate_hz = rate
        self.period_s = 1.0 / rate
        self.max_failures = max_failures
        self.failure: BaseException | None = None
        self._lock = threading.Lock()
        self._totals = _Totals()
        self._trial: _Trial | None = None
        self._last: PowerReading | None = None
        self._last_good_s: float | None = None
        self._gap_open = False
        self._tick0_s: float | None = None
        self._last_tick = -1
        self._consecutive_failures = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    # --- one sample ---------------------------------------------------------------------------

    def sample_once(self) -> PowerReading | None:
        """Take one sample now and account for it; None if it was lost (reset or bus error)."""
        t = self.clock()
        try:
            reading = self.sensor.read()
        except SensorResetError:
            self._lost(t, reset=True)
            return None
        except PowerSensorError as exc:
            if self._lost(t, reset=False) >= self.max_failures:
                raise PowerSamplerError(f"the power sensor failed {self.max_failures} times in a row; "
                                        f"last: {exc}") from exc
            return None
        with self._lock:
            self._count_tick(t)
            self._consecutive_failures = 0
            self._integrate(t, reading)
        return reading

    def _count_tick(self, t: float) -> None:
        tot = self._totals
        tot.attempts += 1
        if self._tick0_s is None:
            self._tick0_s, self._last_tick = t, 0
            return
        tick = math.floor((t - self._tick0_s) * self.rate_hz + _TICK_EPSILON)
        if tick > self._last_tick:
            tot.missed += tick - self._last_tick - 1
            self._last_tick = tick

    def _lost(self, t: float, reset: bool) -> int:
        with self._lock:
            self._count_tick(t)
            tot = self._totals
            tot.lost_samples += 1
            if reset:
                tot.resets += 1
            else:
                tot.errors += 1
            self._gap_open = self._last_good_s is not None
            self._consecutive_failures += 1
            return self._consecutive_failures

    def _integrate(self, t: float, reading: PowerReading) -> None:
        tot = self._totals
        last, last_s = self._last, self._last_good_s
        if last is not None and last_s is not None and t > last_s:
            dt = t - last_s
            tot.energy_j += 0.5 * (last.power_w + reading.power_w) * dt
            tot.charge_c += 0.5 * (last.current_a + reading.current_a) * dt
            tot.volt_seconds += 0.5 * (last.voltage_v + reading.voltage_v) * dt
            tot.covered_s += dt
            if self._gap_open:
                tot.lost_s += dt
            # "Stale" means the same conversion as the previous reading, so the first cannot be.
            tot.stale += not reading.fresh
        trial = self._trial
        if trial is not None and trial.backfill:
            trial.backfill = False
            # The trial's first reading stands for the time since it started. A read that began
            # before the trial (a slow bus, a busy computer) is integrated from its own time on,
            # so the part before the start is taken off instead (held_s < 0).
            held_s = t - trial.start_s
            trial.base.energy_j -= reading.power_w * held_s
            trial.base.charge_c -= reading.current_a * held_s
            trial.base.volt_seconds -= reading.voltage_v * held_s
        self._gap_open = False
        tot.samples += 1
        tot.overflows += bool(reading.overflow)
        tot.peak_power_w = max(tot.peak_power_w, reading.power_w)
        if self._trial is not None:
            self._trial.peak_power_w = max(self._trial.peak_power_w, reading.power_w)
        self._last, self._last_good_s = reading, t

    def _totals_at(self, t: float) -> _Totals:
        """The running totals extended to ``t``, holding the last reading (and counting idle ticks as missed)."""
        snap = _Totals(**asdict(self._totals))
        last, last_s = self._last, self._last_good_s
        if last is not None and last_s is not None and t > last_s:
            dt = t - last_s
            snap.energy_j += last.power_w * dt
            snap.charge_c += last.current_a * dt
            snap.volt_seconds += last.voltage_v * dt
            snap.covered_s += dt
        if self._tick0_s is not None:
            tick = math.floor((t - self._tick0_s) * self.rate_hz + _TICK_EPSILON)
            snap.missed += max(0, tick - self._last_tick - 1)
        return snap

    # --- summaries and trials -------------------------------------------------------------------

    def totals(self) -> PowerSummary:
        """Everything since the sampler started: duration is the time covered by readings."""
        with self._lock:
            tot = self._totals
            rate = (tot.attempts - 1) / tot.covered_s if tot.covered_s > 0 and tot.attempts > 1 else 0.0
            return _summary(tot, _Totals(), tot.covered_s, tot.peak_power_w, rate)

    @property
    def latest_reading(self) -> PowerReading | None:
        return self._last

    @property
    def trial_running(self) -> bool:
        return self._trial is not None

    def start_trial(self) -> None:
        with self._lock:
            if self._trial is not None:
                raise PowerSamplerError("a trial is already running: stop it first")
            t = self.clock()
            last = self._last
            self._trial = _Trial(t, self._totals_at(t), last.power_w if last is not None else -math.inf,
                                 backfill=last is None)

    def current_trial(self) -> PowerSummary:
        """The running trial so far, without stopping it."""
        with self._lock:
            return self._trial_summary(self.clock())

    def stop_trial(self) -> PowerSummary:
        with self._lock:
            summary = self._trial_summary(self.clock())
            self._trial = None
            return summary

    def _trial_summary(self, t: float) -> PowerSummary:
        if self._trial is None:
            raise PowerSamplerError("no trial is running: call start_trial() first")
        end = self._totals_at(t)
        duration = max(0.0, t - self._trial.start_s)
        attempts = end.attempts - self._trial.base.attempts
        rate = attempts / duration if duration > 0 else 0.0
        return _summary(end, self._trial.base, duration, self._trial.peak_power_w, rate)

    # --- the thread -------------------------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> PowerSampler:
        if self.running:
            raise PowerSamplerError("the sampler is already running")
        with self._lock:
            # A pause is not bridged: integration restarts at the first new reading.
            self._last, self._last_good_s, self._gap_open = None, None, False
            self._tick0_s, self._last_tick = None, -1
        self.failure = None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="power-sampler", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> PowerSummary:
        """Stop the thread (if running) and return the totals; ``failure`` says why it died, if it did."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise PowerSamplerError(f"the sampler thread did not stop within {timeout_s:g} s")
            self._thread = None
        return self.totals()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self.sample_once()
                with self._lock:
                    next_s = (self._tick0_s or 0.0) + (self._last_tick + 1) * self.period_s
                delay = next_s - self.clock()
                if delay > 0:
                    self._stop.wait(delay)
        except BaseException as exc:  # noqa: BLE001 - kept for the owner: a dead sampler must not be silent
            self.failure = exc

    def __enter__(self) -> PowerSampler:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _summary(end: _Totals, base: _Totals, duration_s: float, peak: float, rate_hz: float) -> PowerSummary:
    return PowerSummary(
        duration_s=duration_s,
        energy_j=end.energy_j - base.energy_j,
        charge_c=end.charge_c - base.charge_c,
        volt_seconds=end.volt_seconds - base.volt_seconds,
        samples=end.samples - base.samples,
        attempts=end.attempts - base.attempts,
        missed=end.missed - base.missed,
        stale=end.stale - base.stale,
        overflows=end.overflows - base.overflows,
        resets=end.resets - base.resets,
        errors=end.errors - base.errors,
        lost_samples=end.lost_samples - base.lost_samples,
        lost_s=end.lost_s - base.lost_s,
        peak_power_w=peak if peak > -math.inf else 0.0,
        rate_hz=rate_hz,
    )
