"""The onboard runtime's exception tree: one root, a branch per device, standard types mixed in.

A timeout is also a ``TimeoutError``, a bad reply also a ``ValueError`` where that helps callers
that only know the standard types. Device modules subclass these branches.
"""

from __future__ import annotations


class RobotError(Exception):
    """Root of every error the onboard runtime raises on purpose."""


class BusError(RobotError):
    """The servo bus: port, protocol or servo trouble."""


class BusTimeoutError(BusError, TimeoutError):
    """A servo did not answer in time."""


class PowerSensorError(RobotError):
    """The power monitor: I2C trouble, an unknown chip, a lost calibration."""


class ConfigError(RobotError, ValueError):
    """The robot's configuration file is missing, malformed or inconsistent."""
