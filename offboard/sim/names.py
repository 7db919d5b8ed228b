"""The names the simulator accepts, importable without numpy or MuJoCo (for fast ``--help``)."""

from __future__ import annotations

#: The terrains, in the issue's order; each has a data file ``terrains/NAME.json``.
TERRAINS = ("flat", "rough", "stairs", "ramp")
#: What ``mean_power_w``, ``energy_j`` and ``efficiency_m_per_j`` are computed from.
POWER_MODELS = ("electrical", "mechanical")
