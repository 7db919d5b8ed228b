"""Dynamixel Protocol 2.0, the host's side, pure: CRC, byte stuffing, instruction packets, status values.

No I/O here. The robot's driver builds its instructions with these builders and reads status
packets into ``Status``. The servo's side (decoding instructions, encoding status packets, a stream
parser) belongs to the simulated servos, which build on this module's CRC, stuffing and framing
(``encode_packet``) rather than a copy of them.

Instruction packet: ``FF FF FD 00 | ID | LEN_L LEN_H | INST | params | CRC_L CRC_H``, LEN = params + 3.
Status packet:      ``FF FF FD 00 | ID | LEN_L LEN_H | 55 | ERR | params | CRC_L CRC_H``, LEN = params + 4.
From the instruction byte to the last parameter every ``FF FF FD`` is followed by an extra ``FD``
(byte stuffing); LEN counts the stuffed bytes and the CRC (CRC-16/BUYPASS) covers the stuffed
packet from the header to the last parameter. Multi-byte fields are little-endian.

Packets are values: ``Instruction(servo_id, instruction, params)``, ``encode()``-d to bytes
(``encode_packet``), with one builder per instruction (``ping``, ``read``, ...); ``Status(servo_id,
error, params)`` is a status packet as received.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum

from firmware_py.xl320.errors import ProtocolError

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 252
#: Largest LEN field accepted: the ROBOTIS SDK's buffer size, far above any XL-320 packet.
MAX_LENGTH = 1024
#: A status packet with no parameters: header, ID, LEN, 0x55, ERR, CRC.
MIN_STATUS_PACKET = 11

ALERT_BIT = 0x80
ERROR_NUMBER_MASK = 0x7F


class Inst(IntEnum):
    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    BULK_READ = 0x92
    BULK_WRITE = 0x93


class ErrorNumber(IntEnum):
    """Bits 0-6 of a status packet's error byte."""

    NONE = 0
    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


class FactoryResetOption(IntEnum):
    ALL = 0xFF
    KEEP_ID = 0x01
    KEEP_ID_AND_BAUD = 0x02


# --- CRC-16/BUYPASS: poly 0x8005, init 0, not reflected, no final xor ---------------------------

def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/BUYPASS of ``data`` (continuing from ``crc``); ``crc16(b"123456789") == 0xFEE8``."""
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[((crc >> 8) ^ byte) & 0xFF]
    return crc


# --- byte stuffing -------------------------------------------------------------------------------

def stuff(body: bytes) -> bytes:
    """Insert an ``FD`` after every ``FF FF FD`` of ``body`` (instruction byte to last parameter)."""
    if b"\xff\xff\xfd" not in body:
        return bytes(body)
    out = bytearray()
    prev2 = prev1 = -1
    for byte in body:
        out.append(byte)
        if byte == 0xFD and prev1 == 0xFF and prev2 == 0xFF:
            out.append(0xFD)
            prev2, prev1 = prev1, 0xFD
            continue
        prev2, prev1 = prev1, byte
    return bytes(out)


# --- packets -------------------------------------------------------------------------------------

def check_id(servo_id: int, allow_broadcast: bool = True) -> None:
    """``ProtocolError`` unless ``servo_id`` is a servo ID (0..252) or, if allowed, broadcast (254)."""
    if not isinstance(servo_id, int) or not (0 <= servo_id <= MAX_ID or (allow_broadcast and servo_id == BROADCAST_ID)):
        raise ProtocolError(f"servo ID {servo_id!r} outside 0..{MAX_ID}" + (" (or 254 broadcast)" if allow_broadcast else ""))


def encode_packet(servo_id: int, body: bytes) -> bytes:
    """Header, ID, LEN, the stuffed ``body`` (instruction or 0x55 onwards) and its CRC."""
    stuffed = stuff(body)
    length = len(stuffed) + 2
    if length > MAX_LENGTH:
        raise ProtocolError(f"packet body of {len(stuffed)} bytes exceeds the {MAX_LENGTH}-byte limit")
    head = HEADER + bytes((servo_id, length & 0xFF, length >> 8))
    crc = crc16(stuffed, crc16(head))
    return head + stuffed + bytes((crc & 0xFF, crc >> 8))


@dataclass(frozen=True, slots=True)
class Instruction:
    """An instruction packet: what a host sends."""

    servo_id: int
    instruction: int
    params: bytes = b""

    def encode(self) -> bytes:
        check_id(self.servo_id)
        if not 0 <= self.instruction <= 0xFF or self.instruction == Inst.STATUS:
            raise ProtocolError(f"instruction byte {self.instruction!r} is not an instruction")
        return encode_packet(self.servo_id, bytes((self.instruction,)) + bytes(self.params))

    @property
    def broadcast(self) -> bool:
        return self.servo_id == BROADCAST_ID


@dataclass(frozen=True, slots=True)
class Status:
    """A status packet as received: what a servo answered."""

    servo_id: int
    error: int = 0
    params: bytes = b""

    @property
    def alert(self) -> bool:
        return bool(self.error & ALERT_BIT)

    @property
    def error_number(self) -> int:
        return self.error & ERROR_NUMBER_MASK


def _u16(value: int) -> bytes:
    if not 0 <= value <= 0xFFFF:
        raise ProtocolError(f"value {value!r} does not fit 16 bits")
    return bytes((value & 0xFF, value >> 8))


def _le(data: bytes, offset: int) -> int:
    return data[offset] | (data[offset + 1] << 8)


# --- builders (host side) -----------------------------------------------------------------------

def ping(servo_id: int) -> Instruction:
    check_id(servo_id)
    return Instruction(servo_id, Inst.PING)


def read(servo_id: int, address: int, length: int) -> Instruction:
    check_id(servo_id, allow_broadcast=False)
    return Instruction(servo_id, Inst.READ, _u16(address) + _u16(length))


def write(servo_id: int, address: int, data: bytes) -> Instruction:
    check_id(servo_id)
    return Instruction(servo_id, Inst.WRITE, _u16(address) + bytes(data))


def reg_write(servo_id: int, address: int, data: bytes) -> Instruction:
    check_id(servo_id)
    return Instruction(servo_id, Inst.REG_WRITE, _u16(address) + bytes(data))


def action(servo_id: int = BROADCAST_ID) -> Instruction:
    check_id(servo_id)
    return Instruction(servo_id, Inst.ACTION)


def factory_reset(servo_id: int, option: int = FactoryResetOption.ALL) -> Instruction:
    check_id(servo_id)
    return Instruction(servo_id, Inst.FACTORY_RESET, bytes((int(option),)))


def reboot(servo_id: int) -> Instruction:
    check_id(servo_id)
    return Instruction(servo_id, Inst.REBOOT)


def sync_read(address: int, length: int, ids: Sequence[int]) -> Instruction:
    for servo_id in ids:
        check_id(servo_id, allow_broadcast=False)
    if not ids:
        raise ProtocolError("a sync read needs at least one servo ID")
    return Instruction(BROADCAST_ID, Inst.SYNC_READ, _u16(address) + _u16(length) + bytes(ids))


def sync_write(address: int, length: int, items: Iterable[tuple[int, bytes]]) -> Instruction:
    params = bytearray(_u16(address) + _u16(length))
    count = 0
    for servo_id, data in items:
        check_id(servo_id, allow_broadcast=False)
        if len(data) != length:
            raise ProtocolError(f"sync write data for ID {servo_id} has {len(data)} bytes, not {length}")
        params.append(servo_id)
        params += data
        count += 1
    if not count:
        raise ProtocolError("a sync write needs at least one servo")
    return Instruction(BROADCAST_ID, Inst.SYNC_WRITE, bytes(params))


def bulk_read(items: Iterable[tuple[int, int, int]]) -> Instruction:
    """``items``: (servo ID, address, length) per servo, in the order they will answer."""
    params = bytearray()
    for servo_id, address, length in items:
        check_id(servo_id, allow_broadcast=False)
        params.append(servo_id)
        params += _u16(address) + _u16(length)
    if not params:
        raise ProtocolError("a bulk read needs at least one servo")
    return Instruction(BROADCAST_ID, Inst.BULK_READ, bytes(params))


def bulk_write(items: Iterable[tuple[int, int, bytes]]) -> Instruction:
    """``items``: (servo ID, address, data) per servo."""
    params = bytearray()
    for servo_id, address, data in items:
        check_id(servo_id, allow_broadcast=False)
        params.append(servo_id)
        params += _u16(address) + _u16(len(data)) + bytes(data)
    if not params:
        raise ProtocolError("a bulk write needs at least one servo")
    return Instruction(BROADCAST_ID, Inst.BULK_WRITE, bytes(params))


# --- reading a status packet -------------------------------------------------------------------

def decode_ping_reply(reply: Status) -> tuple[int, int]:
    """(model number, firmware version) from a ping's status packet."""
    if len(reply.params) != 3:
        raise ProtocolError(f"ping reply from ID {reply.servo_id} has {len(reply.params)} parameter bytes, not 3")
    return _le(reply.params, 0), reply.params[2]
