"""The XL-320 control table as the robot's driver sees it: address, size, access, range, EEPROM or RAM.

The driver validates a value against its register before it writes (``Register.encode``), names
what it reads (``register``, ``BY_NAME``), and knows that EEPROM registers (addresses 0-18) take
a write only while torque is off. Ranges follow the stricter reading where the ROBOTIS e-manual
contradicts itself: voltage limits (13, 14) 50-160 (5.0-16.0 V), not 50-250; temperature limit
(12) 0-100 C, not 0-150; the input-voltage bit of hardware error status (50) is 0x04, as in the
shutdown register (18), not 0x10.

The simulated servo declares its own table from the datasheet; a test holds the two together.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum

MODEL_NUMBER = 350  # XL-320
MODEL_NAME = "XL-320"


class Area(Enum):
    EEPROM = "EEPROM"
    RAM = "RAM"


class Access(Enum):
    R = "R"
    RW = "RW"


class ControlMode(IntEnum):
    WHEEL = 1
    JOINT = 2


class HardwareError(IntEnum):
    """Bits of hardware error status (50); the shutdown register (18) uses the same bits."""

    OVERLOAD = 0x01
    OVERHEAT = 0x02
    INPUT_VOLTAGE = 0x04


HARDWARE_ERROR_NAMES = {bit: bit.name.lower() for bit in HardwareError}

#: Baud-rate register value -> bits per second.
BAUD_RATES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000}
#: Return delay register: units of 2 microseconds.
RETURN_DELAY_UNIT_S = 2e-6


@dataclass(frozen=True)
class Register:
    name: str
    address: int
    size: int
    access: Access
    area: Area
    default: int | None  # None: the servo fills it (model, firmware, live readings)
    minimum: int = 0
    maximum: int = 0
    unit: str = ""

    @property
    def writable(self) -> bool:
        return self.access is Access.RW

    @property
    def end(self) -> int:
        return self.address + self.size

    def check(self, value: int) -> None:
        """Raise ``ValueError`` naming the register if ``value`` is outside its range."""
        if not self.minimum <= value <= self.maximum:
            raise ValueError(f"{self.name} (address {self.address}) value {value} outside "
                             f"{self.minimum}..{self.maximum}")

    def encode(self, value: int) -> bytes:
        self.check(value)
        return value.to_bytes(self.size, "little")

    def decode(self, data: bytes) -> int:
        if len(data) != self.size:
            raise ValueError(f"{self.name} needs {self.size} byte(s), got {len(data)}")
        return int.from_bytes(data, "little")


E, R_ = Area.EEPROM, Area.RAM
RO, RW = Access.R, Access.RW

TABLE: tuple[Register, ...] = (
    Register("model_number", 0, 2, RO, E, MODEL_NUMBER, 0, 0xFFFF),
    Register("firmware_version", 2, 1, RO, E, None, 0, 0xFF),
    Register("id", 3, 1, RW, E, 1, 0, 252),
    Register("baud_rate", 4, 1, RW, E, 3, 0, 3, "0: 9600, 1: 57600, 2: 115200, 3: 1 Mbps"),
    Register("return_delay_time", 5, 1, RW, E, 250, 0, 254, "2 us"),
    Register("cw_angle_limit", 6, 2, RW, E, 0, 0, 1023, "0.29 deg"),
    Register("ccw_angle_limit", 8, 2, RW, E, 1023, 0, 1023, "0.29 deg"),
    Register("control_mode", 11, 1, RW, E, ControlMode.JOINT, 1, 2, "1 wheel, 2 joint"),
    Register("temperature_limit", 12, 1, RW, E, 65, 0, 100, "C"),
    Register("min_voltage_limit", 13, 1, RW, E, 60, 50, 160, "0.1 V"),
    Register("max_voltage_limit", 14, 1, RW, E, 90, 50, 160, "0.1 V"),
    Register("max_torque", 15, 2, RW, E, 1023, 0, 1023, "0.1 %"),
    Register("status_return_level", 17, 1, RW, E, 2, 0, 2, "0 ping only, 1 reads too, 2 all"),
    Register("shutdown", 18, 1, RW, E, 3, 0, 7, "bits: 0 overload, 1 overheat, 2 input voltage"),
    Register("torque_enable", 24, 1, RW, R_, 0, 0, 1),
    Register("led", 25, 1, RW, R_, 0, 0, 7, "bits: 0 red, 1 green, 2 blue"),
    Register("d_gain", 27, 1, RW, R_, 0, 0, 254),
    Register("i_gain", 28, 1, RW, R_, 0, 0, 254),
    Register("p_gain", 29, 1, RW, R_, 32, 0, 254),
    Register("goal_position", 30, 2, RW, R_, 0, 0, 1023, "0.29 deg"),
    Register("moving_speed", 32, 2, RW, R_, 0, 0, 2047, "wheel: 0.1 % output, bit 10 direction"),
    Register("torque_limit", 35, 2, RW, R_, 1023, 0, 1023, "0.1 %"),
    Register("present_position", 37, 2, RO, R_, None, 0, 1023, "0.29 deg"),
    Register("present_speed", 39, 2, RO, R_, None, 0, 2047, "0.111 rpm, bit 10 direction"),
    Register("present_load", 41, 2, RO, R_, None, 0, 2047, "0.1 %, bit 10 direction"),
    Register("present_voltage", 45, 1, RO, R_, None, 0, 255, "0.1 V"),
    Register("present_temperature", 46, 1, RO, R_, None, 0, 255, "C"),
    Register("registered_instruction", 47, 1, RO, R_, 0, 0, 1),
    Register("moving", 49, 1, RO, R_, 0, 0, 1),
    Register("hardware_error_status", 50, 1, RO, R_, 0, 0, 7, "bits as shutdown"),
    Register("punch", 51, 2, RW, R_, 32, 0, 1023),
)
del E, R_, RO, RW

BY_NAME: dict[str, Register] = {r.name: r for r in TABLE}


def register(name: str) -> Register:
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"the XL-320 has no register {name!r}") from None


def hardware_error_names(bits: int) -> list[str]:
    return [name for bit, name in HARDWARE_ERROR_NAMES.items() if bits & bit]
