"""The XL-320 control table as data: address, size, access, range, EEPROM or RAM, unit.

Both the robot's driver (to validate before it writes, and to name what it reads) and the
simulated servo (to answer as the real one does) use these declarations.

Rules the simulated servo applies and the driver relies on:
- EEPROM (addresses 0-18) is writable only while torque is off; otherwise an access error.
- A write must cover whole registers, all writable; an undefined or read-only byte in the span is
  an access error, a register cut in half a data length error, a value outside the register's
  range a data range error. A rejected write changes nothing.
- A read may span the undefined gaps (they read as 0) but not run past the end of the table.

Where the ROBOTIS e-manual contradicts itself we take the STRICTER reading, so code that works
against the simulated servo never depends on the laxer one:
- voltage limits (13, 14): range 50-160 (5.0-16.0 V), not 50-250;
- temperature limit (12): range 0-100 C, not 0-150;
- the input-voltage bit of hardware error status (50) is 0x04 (bit 2), as in the shutdown
  register (18) on the same page, not 0x10.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum

from firmware_py.xl320.protocol import ErrorNumber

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
TABLE_SIZE = max(r.end for r in TABLE)  # 53
EEPROM_END = max(r.end for r in TABLE if r.area is Area.EEPROM)  # 19

#: The register each defined byte belongs to (None for the undefined gaps).
_OWNER: list[Register | None] = [None] * TABLE_SIZE
for _reg in TABLE:
    for _a in range(_reg.address, _reg.end):
        _OWNER[_a] = _reg
del _reg, _a


def register(name: str) -> Register:
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"the XL-320 has no register {name!r}") from None


def owner(address: int) -> Register | None:
    """The register a byte address belongs to, None for an undefined address."""
    return _OWNER[address] if 0 <= address < TABLE_SIZE else None


def defaults(firmware_version: int) -> bytearray:
    """The whole table as a factory-fresh servo holds it (live readings zero)."""
    image = bytearray(TABLE_SIZE)
    for reg in TABLE:
        value = firmware_version if reg.name == "firmware_version" else (reg.default or 0)
        image[reg.address:reg.end] = value.to_bytes(reg.size, "little")
    return image


class Refused(ValueError):
    """Why a servo refuses a read or write; ``error_number`` is its Protocol 2.0 error number."""

    def __init__(self, message: str, error_number: int) -> None:
        super().__init__(message)
        self.error_number = error_number


ACCESS_ERROR = ErrorNumber.ACCESS
DATA_RANGE_ERROR = ErrorNumber.DATA_RANGE
DATA_LENGTH_ERROR = ErrorNumber.DATA_LENGTH


def check_write(address: int, data: bytes, torque_on: bool) -> list[tuple[Register, int]]:
    """The (register, value) pairs a write sets, or ``Refused`` as the servo answers it."""
    end = address + len(data)
    if not data:
        raise Refused("a write with no data", DATA_LENGTH_ERROR)
    if address < 0 or end > TABLE_SIZE:
        raise Refused(f"write of {len(data)} byte(s) at {address} runs past the table (size {TABLE_SIZE})",
                            ACCESS_ERROR)
    out: list[tuple[Register, int]] = []
    a = address
    while a < end:
        reg = _OWNER[a]
        if reg is None:
            raise Refused(f"address {a} is undefined", ACCESS_ERROR)
        if not reg.writable:
            raise Refused(f"{reg.name} (address {reg.address}) is read-only", ACCESS_ERROR)
        if reg.area is Area.EEPROM and torque_on:
            raise Refused(f"{reg.name} is in EEPROM: turn torque off before writing it", ACCESS_ERROR)
        if a != reg.address or reg.end > end:
            raise Refused(f"{reg.name} is {reg.size} bytes at {reg.address}: write all of it",
                                DATA_LENGTH_ERROR)
        value = int.from_bytes(data[a - address:reg.end - address], "little")
        if not reg.minimum <= value <= reg.maximum:
            raise Refused(f"{reg.name} value {value} outside {reg.minimum}..{reg.maximum}", DATA_RANGE_ERROR)
        out.append((reg, value))
        a = reg.end
    return out


def check_read(address: int, length: int) -> None:
    """``Refused`` (as the servo answers) if a read cannot be served; gaps read as 0."""
    if length <= 0:
        raise Refused("a read of no bytes", DATA_LENGTH_ERROR)
    if address < 0 or address + length > TABLE_SIZE:
        raise Refused(f"read of {length} byte(s) at {address} runs past the table (size {TABLE_SIZE})",
                            ACCESS_ERROR)


def hardware_error_names(bits: int) -> list[str]:
    return [name for bit, name in HARDWARE_ERROR_NAMES.items() if bits & bit]
