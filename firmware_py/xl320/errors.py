"""The servo bus's exceptions: one tree under ``firmware_py.errors.BusError``.

::

    BusError
    +-- ProtocolError (also ValueError)        a packet that cannot be built or decoded
    +-- PortError (also OSError)               the port cannot be opened, is busy or went away
    +-- BusTimeoutError (also TimeoutError)
    |   +-- ServoTimeoutError                  a servo did not answer in time (``servo_id``)
    +-- CorruptReplyError                      a reply failed its CRC, was cut short or malformed
    +-- ServoStatusError                       the servo answered with an error number
    |   +-- ResultFailError, InstructionError, CrcError, DataRangeError,
    |       DataLengthError, DataLimitError, AccessError   (one per Protocol 2.0 error number)
    +-- ServoAlertError                        the servo reports a hardware error (alert bit)
    +-- ServoConfigError                       a setting did not read back as written, wrong model

Every error that concerns one servo carries ``servo_id``.
"""

from __future__ import annotations

from firmware_py.errors import BusError, BusTimeoutError


class ProtocolError(BusError, ValueError):
    """A packet that cannot be encoded (bad argument) or decoded (bad bytes)."""


class PortError(BusError, OSError):
    """The serial port cannot be opened or used."""


class ServoTimeoutError(BusTimeoutError):
    """No (complete) reply from a servo within the reply timeout."""

    def __init__(self, message: str, servo_id: int | None = None) -> None:
        super().__init__(message)
        self.servo_id = servo_id


class CorruptReplyError(BusError):
    """A reply arrived but failed its CRC, was cut short, or does not fit the request."""

    def __init__(self, message: str, servo_id: int | None = None) -> None:
        super().__init__(message)
        self.servo_id = servo_id


class ServoStatusError(BusError):
    """The servo answered with a non-zero error number (status byte bits 0-6)."""

    error_number = 0

    def __init__(self, message: str, servo_id: int | None = None, error_byte: int = 0) -> None:
        super().__init__(message)
        self.servo_id = servo_id
        self.error_byte = error_byte

    @property
    def alert(self) -> bool:
        return bool(self.error_byte & 0x80)


class ResultFailError(ServoStatusError):
    error_number = 1


class InstructionError(ServoStatusError):
    error_number = 2


class CrcError(ServoStatusError):
    error_number = 3


class DataRangeError(ServoStatusError):
    error_number = 4


class DataLengthError(ServoStatusError):
    error_number = 5


class DataLimitError(ServoStatusError):
    error_number = 6


class AccessError(ServoStatusError):
    error_number = 7


STATUS_ERRORS: dict[int, type[ServoStatusError]] = {
    cls.error_number: cls
    for cls in (ResultFailError, InstructionError, CrcError, DataRangeError, DataLengthError,
                DataLimitError, AccessError)
}


class ServoAlertError(BusError):
    """The servo's alert bit is set: read its hardware error status (``hardware_error_status``)."""

    def __init__(self, message: str, servo_id: int | None = None, hardware_error_status: int = 0) -> None:
        super().__init__(message)
        self.servo_id = servo_id
        self.hardware_error_status = hardware_error_status


class ServoConfigError(BusError):
    """A servo setting did not read back as written, or the servo is not what was expected."""

    def __init__(self, message: str, servo_id: int | None = None) -> None:
        super().__init__(message)
        self.servo_id = servo_id
