"""The Buehler clock: the 4-parameter clock-driven tripod trajectory, as pure functions of phase.

Within one cycle (local phase u in [0, 1)) a leg turns one full forward revolution, piecewise
linear in time: it comes round the top at the fast rate, crosses the slow arc [start, end] at the
slow rate with the slow phase centred at u = 0.5 (as the original MiniRHex firmware does), then
continues at the fast rate. Angles are in the leg frame (0 = leg straight down, + = forward), in
radians, and *unwrapped*: the angle at phase ``p`` is ``2*pi*floor(p) + local(p mod 1)``, so it
is continuous and strictly increasing in ``p``.

Time enters only through the caller: leg ``i``'s phase is ``t / period + offset_i``. The robot's
loop and the simulator both call these functions with their own clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from shared.angles import TWO_PI
from shared.legs import PHASE_OFFSETS
from shared.schema import Gait


@dataclass(frozen=True)
class BuehlerClock:
    """One gait's trajectory; all angles in rad, times in s, phases in cycles."""

    period_s: float
    duty_factor: float
    slow_start_rad: float
    slow_end_rad: float
    sweep_rad: float = field(init=False, repr=False, compare=False)
    phase_slow_start: float = field(init=False, repr=False, compare=False)
    phase_slow_end: float = field(init=False, repr=False, compare=False)
    slow_per_cycle: float = field(init=False, repr=False, compare=False)
    fast_per_cycle: float = field(init=False, repr=False, compare=False)
    half_fast_arc: float = field(init=False, repr=False, compare=False)
    centre_rad: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.period_s > 0.0:
            raise ValueError(f"period_s must be positive, got {self.period_s!r}")
        if not 0.0 < self.duty_factor < 1.0:
            raise ValueError(f"duty_factor must be inside (0, 1), got {self.duty_factor!r}")
        sweep = self.slow_end_rad - self.slow_start_rad
        if not 0.0 < sweep < TWO_PI:
            raise ValueError(f"the slow arc must be between 0 and 360 deg, got {math.degrees(sweep):g} deg")
        d = self.duty_factor
        fast_arc = TWO_PI - sweep
        # Derived once: the per-tick path uses only these attributes.
        object.__setattr__(self, "sweep_rad", sweep)
        object.__setattr__(self, "phase_slow_start", 0.5 * (1.0 - d))
        object.__setattr__(self, "phase_slow_end", 0.5 * (1.0 + d))
        object.__setattr__(self, "slow_per_cycle", sweep / d)
        object.__setattr__(self, "fast_per_cycle", fast_arc / (1.0 - d))
        object.__setattr__(self, "half_fast_arc", 0.5 * fast_arc)
        object.__setattr__(self, "centre_rad", 0.5 * (self.slow_start_rad + self.slow_end_rad))


    @classmethod
    def from_gait(cls, gait: Gait) -> BuehlerClock:
        return cls(gait.period_s, gait.duty_factor, gait.slow_start_rad, gait.slow_end_rad)

    # Rates

    @property
    def slow_rate_rad_s(self) -> float:
        return self.slow_per_cycle / self.period_s

    @property
    def fast_rate_rad_s(self) -> float:
        return self.fast_per_cycle / self.period_s

    # The trajectory

    def angle(self, phase: float) -> float:
        """Unwrapped leg angle (rad) at ``phase`` (cycles)."""
        turns = math.floor(phase)
        u = phase - turns
        if u < self.phase_slow_start:
            local = self.slow_start_rad - self.fast_per_cycle * (self.phase_slow_start - u)
        elif u < self.phase_slow_end:
            local = self.slow_start_rad + self.slow_per_cycle * (u - self.phase_slow_start)
        else:
            local = self.slow_end_rad + self.fast_per_cycle * (u - self.phase_slow_end)
        return TWO_PI * turns + local

    def rate(self, phase: float) -> float:
        """Leg angular velocity (rad/s) at ``phase``."""
        u = phase - math.floor(phase)
        per_cycle = self.slow_per_cycle if self.phase_slow_start <= u < self.phase_slow_end else self.fast_per_cycle
        return per_cycle / self.period_s

    def in_slow_phase(self, phase: float) -> bool:
        u = phase - math.floor(phase)
        return self.phase_slow_start <= u < self.phase_slow_end

    def phase_of_angle(self, angle_rad: float) -> float:
        """The phase (cycles, unwrapped) at which the trajectory passes ``angle_rad`` (unwrapped).

        The inverse of ``angle``: ``angle(phase_of_angle(a)) == a`` up to rounding.
        """
        origin = self.centre_rad - math.pi  # angle at phase 0
        turns = math.floor((angle_rad - origin) / TWO_PI)
        delta = angle_rad - origin - TWO_PI * turns
        if delta < self.half_fast_arc:
            u = delta / self.fast_per_cycle
        elif delta < self.half_fast_arc + self.sweep_rad:
            u = self.phase_slow_start + (delta - self.half_fast_arc) / self.slow_per_cycle
        else:
            u = self.phase_slow_end + (delta - self.half_fast_arc - self.sweep_rad) / self.fast_per_cycle
        return turns + min(u, math.nextafter(1.0, 0.0))

    def leg_phases(self, t_s: float) -> list[float]:
        """The six legs' phases at time ``t_s`` (leg order 1..6)."""
        base = t_s / self.period_s
        return [base + offset for offset in PHASE_OFFSETS]

    def targets(self, t_s: float) -> list[tuple[float, float]]:
        """(angle rad, rate rad/s) for each of the six legs at time ``t_s``, leg order 1..6."""
        return self.targets_at_phase(t_s / self.period_s)

    def targets_at_phase(self, base_phase: float) -> list[tuple[float, float]]:
        """(angle rad, rate rad/s) for each of the six legs at base phase ``base_phase`` (cycles)."""
        # ``angle`` and ``rate`` fused (the same arithmetic): this runs once per control tick.
        start, end = self.phase_slow_start, self.phase_slow_end
        slow, fast, period = self.slow_per_cycle, self.fast_per_cycle, self.period_s
        out = []
        for offset in PHASE_OFFSETS:
            phase = base_phase + offset
            turns = math.floor(phase)
            u = phase - turns
            if u < start:
                local, per_cycle = self.slow_start_rad - fast * (start - u), fast
            elif u < end:
                local, per_cycle = self.slow_start_rad + slow * (u - start), slow
            else:
                local, per_cycle = self.slow_end_rad + fast * (u - end), fast
            out.append((TWO_PI * turns + local, per_cycle / period))
        return out


def clock_for(gait: Gait) -> BuehlerClock:
    return BuehlerClock.from_gait(gait)
