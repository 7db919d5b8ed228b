"""The runtime names its power sensor by one string; this parses it and opens the sensor.

    CHIP:TARGET[@ADDRESS]
    ina226:/dev/i2c-1@0x40      a real chip on Linux I2C adapter 1 (``ina226:1@0x40`` is the same)
    ina219:unix:/tmp/p.sock@0x41  a simulated chip served by ``rhex-hil power --socket /tmp/p.sock``

CHIP is ina219, ina226 or ina260; ADDRESS is 0x40..0x4F (decimal or 0x hex), 0x40 when left out.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from firmware_py.power.errors import SensorSpecError
from firmware_py.power.i2c import DEFAULT_TIMEOUT_S, open_word_bus
from firmware_py.power.ina import DRIVERS, InaSensor
from firmware_py.power.registers import DEFAULT_MAX_AMPS, DEFAULT_SHUNT_OHM, FIRST_ADDRESS, LAST_ADDRESS

EXAMPLE = "ina226:/dev/i2c-1@0x40 or ina226:unix:/tmp/power.sock@0x40"


@dataclass(frozen=True)
class SensorSpec:
    chip: str
    transport: str  # "i2c" or "unix"
    target: str  # /dev/i2c-N, or the socket path
    address: int

    def __str__(self) -> str:
        where = f"unix:{self.target}" if self.transport == "unix" else self.target
        return f"{self.chip}:{where}@0x{self.address:02X}"


def parse_sensor_spec(text: str) -> SensorSpec:
    """Parse ``CHIP:TARGET[@ADDRESS]``; ``SensorSpecError`` says what is wrong and shows the form."""
    if not isinstance(text, str) or not text.strip():
        raise SensorSpecError(f"empty power sensor spec; expected e.g. {EXAMPLE}")
    chip, sep, rest = text.strip().partition(":")
    chip = chip.lower()
    if not sep or not rest:
        raise SensorSpecError(f"power sensor spec {text!r} has no bus after the chip; expected e.g. {EXAMPLE}")
    if chip not in DRIVERS:
        raise SensorSpecError(f"unknown power sensor chip {chip!r} in {text!r} (known: {', '.join(DRIVERS)})")
    address = FIRST_ADDRESS
    if "@" in rest:
        rest, _, address_text = rest.rpartition("@")
        try:
            address = int(address_text, 0)
        except ValueError:
            raise SensorSpecError(f"bad I2C address {address_text!r} in {text!r}: write it as 0x40..0x4F") from None
        if not FIRST_ADDRESS <= address <= LAST_ADDRESS:
            raise SensorSpecError(f"I2C address 0x{address:02X} in {text!r} is outside the INA range 0x40..0x4F")
    if rest.startswith("unix:"):
        path = rest[len("unix:"):]
        if not path:
            raise SensorSpecError(f"power sensor spec {text!r} names no socket path after 'unix:'")
        return SensorSpec(chip, "unix", path, address)
    if re.fullmatch(r"\d+", rest):
        return SensorSpec(chip, "i2c", f"/dev/i2c-{int(rest)}", address)
    if re.fullmatch(r"/dev/i2c-\d+", rest):
        return SensorSpec(chip, "i2c", rest, address)
    raise SensorSpecError(f"power sensor spec {text!r}: the bus must be /dev/i2c-N, N, or unix:PATH; "
                          f"expected e.g. {EXAMPLE}")


def open_power_sensor(spec: str | SensorSpec, shunt_ohm: float = DEFAULT_SHUNT_OHM,
                      max_amps: float = DEFAULT_MAX_AMPS, *, timeout_s: float = DEFAULT_TIMEOUT_S) -> InaSensor:
    """Open, identify and program the sensor a spec names; the sensor owns (and closes) its bus."""
    parsed = spec if isinstance(spec, SensorSpec) else parse_sensor_spec(spec)
    bus = open_word_bus(parsed.transport, parsed.target, timeout_s)
    try:
        return DRIVERS[parsed.chip](bus, parsed.address, shunt_ohm, max_amps)
    except BaseException:
        bus.close()
        raise
