"""Power sampling on the robot: INA219/INA226/INA260 drivers over I2C, energy accounting, trials.

Layers: ``i2c`` (transport: smbus2 or the simulated chips' Unix socket, framed by ``wire``) ->
``registers`` + ``calibration`` (the chips as data and pure arithmetic) -> ``ina`` (drivers) ->
``sampler`` (fixed-rate sampling, energy, trials). ``spec`` names a sensor by one string.

    sensor = open_power_sensor("ina226:/dev/i2c-1@0x40")
    sampler = PowerSampler(sensor, rate_hz=500.0).start()
    sampler.start_trial(); ...; result = sampler.stop_trial()
    result.energy_j, result.mean_power_w, result.efficiency_m_per_j(distance_m)
"""

from firmware_py.power.errors import (
    ChipMismatchError,
    I2cError,
    I2cNackError,
    I2cTimeoutError,
    PowerSamplerError,
    SensorConfigError,
    SensorResetError,
    SensorSpecError,
)
from firmware_py.power.ina import Ina219, Ina226, Ina260, InaSensor, PowerReading
from firmware_py.power.registers import DEFAULT_MAX_AMPS, DEFAULT_SHUNT_OHM
from firmware_py.power.sampler import PowerSampler, PowerSummary
from firmware_py.power.spec import SensorSpec, open_power_sensor, parse_sensor_spec

__all__ = [
    "DEFAULT_MAX_AMPS", "DEFAULT_SHUNT_OHM", "ChipMismatchError", "I2cError", "I2cNackError", "I2cTimeoutError",
    "Ina219", "Ina226", "Ina260", "InaSensor", "PowerReading", "PowerSampler", "PowerSamplerError",
    "PowerSummary", "SensorConfigError", "SensorResetError", "SensorSpec", "SensorSpecError",
    "open_power_sensor", "parse_sensor_spec",
]
