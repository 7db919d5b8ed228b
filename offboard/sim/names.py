"""The names the simulator accepts, importable without numpy or MuJoCo (for fast ``--help``)."""

from __future__ import annotations

#: The built-in terrains, in the issue's order; each is a terrain file ``terrains/NAME.toml``.
TERRAINS = ("flat", "rough", "stairs", "ramp")
#: What ``mean_power_w``, ``energy_j`` and ``efficiency_m_per_j`` are computed from: the servos'
#: supply power, the positive part of tau x omega, or the paper's signed sum of tau x omega.
POWER_MODELS = ("electrical", "mechanical", "paper")
