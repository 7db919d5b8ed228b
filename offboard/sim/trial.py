"""A trial: the robot's own controller walks the simulated MiniRHex for 10 s, scored as the paper does.

``evaluate`` is the function the optimiser calls (top level and picklable, so it runs in process
pools and on Dask workers; deterministic for the same arguments). A trial is

1. the home keyframe: the robot standing on the terrain, legs at the gait's pose of time 0;
2. ``SETTLE_S`` of holding that pose (stand gain), so the robot comes to rest on its whegs;
3. ``duration_s`` of walking, from which it is scored: the initial pose is taken here.

Control is ``shared.gait_tick`` (the runtime's code) at ``Gains.control_rate_hz``, commands held
between ticks; the measured angles pass through the XL-320's sensor model of
``firmware_py.xl320.units`` (0.29 deg quantisation, None in the 60 deg blind arc).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from firmware_py.xl320.units import raw_to_servo_angle, servo_angle_to_raw
from offboard.sim import scoring, terrains
from offboard.sim.plant import PlantError, RobotPlant, SimulationError
from shared.gait_tick import GaitController, default_mounts
from shared.leg_control import DEFAULT_GAINS, Gains
from shared.schema import Design, design_from_dict

TERRAINS = terrains.TERRAINS
POWER_MODELS = scoring.POWER_MODELS
SETTLE_S = 0.5
MAX_DURATION_S = 600.0

__all__ = ["TERRAINS", "POWER_MODELS", "TrialError", "SimulationError", "evaluate", "run_trial", "sensor_readings"]


class TrialError(ValueError):
    """Arguments a trial cannot run with: a design without morphology, a bad duration."""


def sensor_readings(servo_angles_rad: list[float]) -> list[float | None]:
    """What the six XL-320 position sensors report: quantised, None inside the blind arc."""
    return [raw_to_servo_angle(servo_angle_to_raw(a)) for a in servo_angles_rad]


def _check(design: Any, terrain: str, duration_s: float, power_model: str) -> Design:
    if isinstance(design, Mapping):
        design = design_from_dict(design, require_morphology=True)
    if not isinstance(design, Design):
        raise TrialError(f"expected a Design, got {type(design).__name__}")
    if design.morphology is None:
        raise TrialError("the design has no morphology section: a trial needs wheg lengths and thickness")
    terrains.load_terrain(terrain)
    scoring.check_power_model(power_model)
    if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) or not (
            0.0 < duration_s <= MAX_DURATION_S and math.isfinite(duration_s)):
        raise TrialError(f"duration_s must be in (0, {MAX_DURATION_S:g}] s, got {duration_s!r}")
    return design


def run_trial(design: Design, terrain: str = "flat", duration_s: float = 10.0, seed: int = 0,
              power_model: str = "electrical", gains: Gains = DEFAULT_GAINS,
              on_tick: Callable[[RobotPlant, float], None] | None = None,
              settle_s: float = SETTLE_S) -> tuple[dict, RobotPlant]:
    """Run one trial; returns (metrics, the plant at the end). ``on_tick(plant, t_s)`` is called
    after every control tick of the walk (``t_s`` = clock time), e.g. to grab video frames."""
    design = _check(design, terrain, duration_s, power_model)
    plant = RobotPlant(design, terrain, seed)
    controller = GaitController(design.gait, default_mounts(plant.zero_offsets_rad), gains)
    tick_s = controller.tick_s
    try:
        for _ in range(int(round(settle_s / tick_s))):
            plant.advance(tick_s, controller.hold(sensor_readings(plant.servo_angles_rad())))
        plant.start_scoring()
        for k in range(max(1, int(round(duration_s / tick_s)))):
            t_s = k * tick_s
            plant.advance(tick_s, controller.tick(t_s, sensor_readings(plant.servo_angles_rad())))
            if on_tick is not None:
                on_tick(plant, t_s + tick_s)
    except PlantError as exc:  # the controller produced something the plant refuses: a bug, not a user error
        raise SimulationError(f"controller output rejected by the plant: {exc}") from exc
    metrics = plant.metrics(power_model)
    metrics.update({"terrain": terrain, "seed": int(seed)})
    return metrics, plant


def evaluate(design: Design, terrain: str = "flat", duration_s: float = 10.0, seed: int = 0,
             power_model: str = "electrical") -> dict:
    """Simulate one trial and return its metrics (JSON-serialisable, units in the key names).

    At least ``distance_m``, ``speed_mps``, ``mean_power_w``, ``energy_j``, ``efficiency_m_per_j``
    and ``fell``; also cost of transport, flipped, tilt, lateral drift, heading change, and the
    energies of every power model. A fall is a real outcome: its metrics are returned. Raises a
    ``ValueError`` (``TrialError``, ``TerrainError``, ``ScoringError``, ``DesignError``) for an
    unknown terrain or power model or a design without morphology, and ``SimulationError`` if
    MuJoCo goes unstable.
    """
    metrics, _ = run_trial(design, terrain, duration_s, seed, power_model)
    return metrics
