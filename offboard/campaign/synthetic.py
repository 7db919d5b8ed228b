"""A synthetic evaluator whose best design depends on the terrain, for campaign dry runs and tests.

``offboard.opt.synthetic`` ignores the terrain, so all of a campaign's studies would find the same
design. Here each terrain (by name, through a CRC of it, so any name works and every process agrees)
has its own efficiency peak and speed peak in the unit cube: a design optimised on one terrain does
worse on the others, as the paper found on the robot. ``SEEDED_TERRAINS`` tells the campaign which
grounds depend on the seed: on those the seed scales every design's metrics alike (a harder or
easier patch of ground), so rankings hold across seeds while means over seeds are still exercised.

Metrics use the simulator's keys. ``fell`` is set where the duty-factor coordinate is under 0.05.
"""

from __future__ import annotations

import math
import time
import zlib
from typing import Any

from offboard.opt.space import design_to_unit
from shared.schema import Design

SEEDED_TERRAINS = ("rough",)
PEAK_EFFICIENCY_M_PER_J = 0.08
PEAK_SPEED_MPS = 0.15


def peak(terrain: str, metric: str) -> tuple[float, ...]:
    """The unit-cube point where ``metric`` peaks on ``terrain``: each coordinate 0.25 or 0.75 (a corner
    of the inner cube, picked by the name's CRC), so that different terrains' peaks lie far apart."""
    bits = zlib.crc32(f"{terrain}/{metric}".encode())
    return tuple(0.75 if bits >> i & 1 else 0.25 for i in range(7))


def ground_factor(terrain: str, seed: int) -> float:
    """How the seed's ground scales every design's metrics (1 on a terrain that ignores the seed)."""
    if terrain not in SEEDED_TERRAINS:
        return 1.0
    return 1.0 + 0.05 * math.sin(1.0 + 2.3 * seed)


def _bump(u: tuple[float, ...], centre: tuple[float, ...]) -> float:
    return math.exp(-6.0 * sum((a - b) ** 2 for a, b in zip(u, centre)))


def _metrics(design: Design, terrain: str, duration_s: float, seed: int) -> dict[str, Any]:
    if not isinstance(terrain, str) or not terrain:
        raise ValueError(f"terrain must be a name, got {terrain!r}")
    u = design_to_unit(design)
    factor = ground_factor(terrain, seed)
    efficiency = factor * (0.01 + PEAK_EFFICIENCY_M_PER_J * _bump(u, peak(terrain, "efficiency")))
    speed = factor * (0.02 + PEAK_SPEED_MPS * _bump(u, peak(terrain, "speed")))
    distance = speed * duration_s
    energy = distance / efficiency
    return {"distance_m": distance, "speed_mps": speed, "energy_j": energy, "mean_power_w": energy / duration_s,
            "efficiency_m_per_j": efficiency, "fell": u[1] < 0.05, "terrain": terrain, "seed": seed,
            "duration_s": duration_s}


def terrain_trial(design: Design, terrain: str = "flat", duration_s: float = 10.0, seed: int = 0,
                  power_model: str = "electrical") -> dict[str, Any]:
    """Instant synthetic trial with a terrain-specific optimum."""
    return _metrics(design, terrain, duration_s, seed)


def paced_terrain_trial(design: Design, terrain: str = "flat", duration_s: float = 10.0, seed: int = 0,
                        power_model: str = "electrical") -> dict[str, Any]:
    """As ``terrain_trial`` but takes ``duration_s / 50`` s of wall time, so a campaign can be killed midway."""
    time.sleep(duration_s / 50.0)
    return _metrics(design, terrain, duration_s, seed)
