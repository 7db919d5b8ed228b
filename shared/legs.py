"""The MiniRHex leg layout: servo IDs, sides, positions along the body, tripods and mirroring.

Leg numbers follow the robot: 1 front-left, 2 mid-left, 3 rear-left, 4 front-right, 5 mid-right,
6 rear-right. Tripod A = {1, 3, 5}, tripod B = {2, 4, 6}, half a period apart. Right-side servos
are mounted mirrored, so their angles and speeds are negated at the servo edge only; everything
above that edge works in the leg frame (0 = straight down, + = forward rotation).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Leg:
    number: int          # 1..6, also the default servo ID
    name: str
    side: str            # "left" | "right"
    position: str        # "front" | "middle" | "back"
    phase_offset: float  # cycles added to the clock phase (0 or 0.5)

    @property
    def mirror_sign(self) -> int:
        """+1 left, -1 right: multiply leg-frame angles and speeds by this at the servo edge."""
        return 1 if self.side == "left" else -1


LEGS: tuple[Leg, ...] = (
    Leg(1, "front_left", "left", "front", 0.0),
    Leg(2, "middle_left", "left", "middle", 0.5),
    Leg(3, "rear_left", "left", "back", 0.0),
    Leg(4, "front_right", "right", "front", 0.5),
    Leg(5, "middle_right", "right", "middle", 0.0),
    Leg(6, "rear_right", "right", "back", 0.5),
)

LEG_NUMBERS = tuple(leg.number for leg in LEGS)
PHASE_OFFSETS = tuple(leg.phase_offset for leg in LEGS)
MIRROR_SIGNS = tuple(leg.mirror_sign for leg in LEGS)
TRIPOD_A = tuple(leg.number for leg in LEGS if leg.phase_offset == 0.0)
TRIPOD_B = tuple(leg.number for leg in LEGS if leg.phase_offset == 0.5)
