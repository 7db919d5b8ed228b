"""The HIL suite's rig: simulated hardware by default, a real robot when ``RHEX_HIL_BUS`` names its port.

``rhex-hil bus --pty`` runs unless ``RHEX_HIL_BUS`` names a real servo bus, and ``rhex-hil power``
unless ``RHEX_HIL_POWER`` names a real sensor spec (or ``none``); the processes themselves are
``hil.rig``'s. The environment is read here, for pytest, and nowhere a command imports.
"""

from __future__ import annotations

import os
from pathlib import Path

from hil.rig import (
    TOLERANT_MAX_BUS_FAILURES,
    Robot,
    Service,
    SimulatedHardware,
    module_cmd,
    start_robot,
    start_simulated_hardware,
    tolerant_config,
)

__all__ = ["REAL_BUS", "REAL_POWER", "TOLERANT_MAX_BUS_FAILURES", "Robot", "Service", "SimulatedHardware",
           "module_cmd", "start_hardware", "start_robot", "tolerant_config"]

REAL_BUS = os.environ.get("RHEX_HIL_BUS") or None
REAL_POWER = os.environ.get("RHEX_HIL_POWER") or None


def start_hardware(workdir: Path, faults: tuple[str, ...] = (), realtime: bool = True,
                   power_amps: float = 0.5) -> SimulatedHardware:
    """The real robot's bus and sensor when ``RHEX_HIL_BUS`` is set, else the simulated ones."""
    if REAL_BUS:
        workdir.mkdir(parents=True, exist_ok=True)
        power = None if REAL_POWER in (None, "none") else REAL_POWER
        return SimulatedHardware(workdir, REAL_BUS, power, None)
    return start_simulated_hardware(workdir, faults, realtime, power_amps)
