"""Angle constants and the one wrap-around function every layer uses (radians)."""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi
DEG = math.pi / 180.0


def wrap_angle(angle_rad: float) -> float:
    """Shortest signed equivalent of ``angle_rad`` in [-pi, pi)."""
    return (angle_rad + math.pi) % TWO_PI - math.pi
