"""One control tick of the whole robot, in the servo frame: readings in, six output ratios out.

The robot's runtime and the MuJoCo trial both call this, at ``Gains.control_rate_hz``, so the
simulated robot is driven by the same code as the real one. Per leg, the tick

1. turns the servo-frame reading (rad, or None while the sensor is blind) into the leg frame
   (``servo = mirror_sign * leg + zero_offset``, the mounting of ``shared.xl320_units``),
2. runs ``shared.leg_control.leg_command`` against the Buehler clock's target,
3. mirrors the leg-frame output ratio back to the servo frame (right-side servos are mounted
   mirrored, so their speed commands are negated).

``servo_commands`` is the pure core (states in, states out); ``GaitController`` keeps the six leg
states between ticks for a caller's loop. Pure Python, no numpy: the robot imports it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from shared.buehler import BuehlerClock, clock_for
from shared.leg_control import DEFAULT_GAINS, Gains, LegState, leg_command
from shared.legs import LEGS
from shared.schema import Gait
from shared.xl320_units import DEFAULT_ZERO_OFFSET_RAD, dead_zone_centre_leg

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class LegMount:
    """How one leg's servo is mounted: its mirror sign and the servo angle of leg angle 0."""

    number: int
    mirror_sign: int
    zero_offset_rad: float = DEFAULT_ZERO_OFFSET_RAD
    #: Leg-frame angle at the middle of the sensor's blind arc (derived; computed once per mount).
    dead_zone_centre_leg_rad: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.mirror_sign not in (1, -1):
            raise ValueError(f"leg {self.number}: mirror_sign must be +1 or -1, got {self.mirror_sign!r}")
        object.__setattr__(self, "dead_zone_centre_leg_rad",
                           dead_zone_centre_leg(self.mirror_sign, self.zero_offset_rad))


def default_mounts(zero_offsets_rad: Sequence[float] | None = None) -> tuple[LegMount, ...]:
    """The six mounts in leg order 1..6; ``zero_offsets_rad`` overrides the default per leg."""
    if zero_offsets_rad is None:
        zero_offsets_rad = [DEFAULT_ZERO_OFFSET_RAD] * len(LEGS)
    if len(zero_offsets_rad) != len(LEGS):
        raise ValueError(f"expected {len(LEGS)} zero offsets (legs 1..6), got {len(zero_offsets_rad)}")
    return tuple(LegMount(leg.number, leg.mirror_sign, float(z)) for leg, z in zip(LEGS, zero_offsets_rad))


DEFAULT_MOUNTS = default_mounts()


def servo_commands(targets: Sequence[tuple[float, float]], readings_servo_rad: Sequence[float | None],
                   states: Sequence[LegState], mounts: Sequence[LegMount] = DEFAULT_MOUNTS,
                   kp_per_s: float = DEFAULT_GAINS.kp_walk_per_s,
                   gains: Gains = DEFAULT_GAINS) -> tuple[list[float], list[LegState]]:
    """Six servo-frame output ratios in [-1, 1] and the six new leg states.

    ``targets`` are leg-frame (angle rad, rate rad/s) per leg (``BuehlerClock.targets``);
    ``readings_servo_rad`` are the servo-frame angles as read (None inside the blind arc).
    """
    if not len(targets) == len(readings_servo_rad) == len(states) == len(mounts):
        raise ValueError("targets, readings, states and mounts must have one entry per leg")
    ratios: list[float] = []
    new_states: list[LegState] = []
    command = leg_command
    for (target, rate), reading, state, mount in zip(targets, readings_servo_rad, states, mounts):
        sign = mount.mirror_sign
        # servo_to_leg_angle of shared.xl320_units, written out (six legs at 200 Hz)
        measured = None if reading is None else (sign * (reading - mount.zero_offset_rad) + _PI) % _TWO_PI - _PI
        ratio, state = command(target, rate, measured, mount.dead_zone_centre_leg_rad, kp_per_s, state, gains)
        ratios.append(sign * ratio)
        new_states.append(state)
    return ratios, new_states


class GaitController:
    """The tripod gait's control loop for six legs: call ``tick`` at ``gains.control_rate_hz``.

    ``tick(t_s, readings)`` walks (trajectory at clock time ``t_s``, walk gain); ``hold(readings)``
    stands at the trajectory's pose of ``hold_time_s`` with zero feed-forward and the stand gain.
    """

    def __init__(self, gait_or_clock: Gait | BuehlerClock, mounts: Sequence[LegMount] = DEFAULT_MOUNTS,
                 gains: Gains = DEFAULT_GAINS) -> None:
        self.clock = gait_or_clock if isinstance(gait_or_clock, BuehlerClock) else clock_for(gait_or_clock)
        self.mounts = tuple(mounts)
        if len(self.mounts) != len(LEGS):
            raise ValueError(f"expected {len(LEGS)} leg mounts, got {len(self.mounts)}")
        self.gains = gains
        self.states: list[LegState] = [LegState() for _ in self.mounts]

    @property
    def tick_s(self) -> float:
        return 1.0 / self.gains.control_rate_hz

    def reset(self) -> None:
        self.states = [LegState() for _ in self.mounts]

    def tick(self, t_s: float, readings_servo_rad: Sequence[float | None]) -> list[float]:
        ratios, self.states = servo_commands(self.clock.targets(t_s), readings_servo_rad, self.states,
                                             self.mounts, self.gains.kp_walk_per_s, self.gains)
        return ratios

    def hold(self, readings_servo_rad: Sequence[float | None], hold_time_s: float = 0.0) -> list[float]:
        targets = [(angle, 0.0) for angle, _ in self.clock.targets(hold_time_s)]
        ratios, self.states = servo_commands(targets, readings_servo_rad, self.states, self.mounts,
                                             self.gains.kp_stand_per_s, self.gains)
        return ratios
