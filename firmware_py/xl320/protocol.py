"""Dynamixel Protocol 2.0, pure: CRC, byte stuffing, packet builders and decoders, a stream parser.

No I/O here; the robot's driver and the simulated servos both use this module.

Instruction packet: ``FF FF FD 00 | ID | LEN_L LEN_H | INST | params | CRC_L CRC_H``, LEN = params + 3.
Status packet:      ``FF FF FD 00 | ID | LEN_L LEN_H | 55 | ERR | params | CRC_L CRC_H``, LEN = params + 4.
From the instruction byte to the last parameter every ``FF FF FD`` is followed by an extra ``FD``
(byte stuffing); LEN counts the stuffed bytes and the CRC (CRC-16/BUYPASS) covers the stuffed
packet from the header to the last parameter. Multi-byte fields are little-endian.

Packets are values: ``Instruction(servo_id, instruction, params)`` and ``Status(servo_id, error,
params)``, ``encode()``-d to bytes. Each instruction has a builder (``ping``, ``read``, ...) and
``decode_request`` turns a received instruction into a typed request (``Read(address, length)``,
``SyncWrite(address, length, items)`` ...), raising ``RequestError`` with the Protocol 2.0 error
number a servo answers with. ``PacketParser`` finds packets in a byte stream, resynchronises after
garbage or a bad CRC and never raises.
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
#: Bytes around the body: header (4), ID (1), LEN (2), CRC (2).
FRAME_OVERHEAD = 9
#: A status packet with no parameters: header, ID, LEN, 0x55, ERR, CRC.
MIN_STATUS_PACKET = 11
BITS_PER_BYTE_ON_WIRE = 10  # 8N1: start bit, 8 data bits, stop bit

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


def unstuff(body: bytes) -> bytes:
    """Inverse of ``stuff``; raises ``ProtocolError`` where an ``FF FF FD`` lacks its extra ``FD``."""
    if b"\xff\xff\xfd" not in body:
        return bytes(body)
    out = bytearray()
    prev2 = prev1 = -1
    i, n = 0, len(body)
    while i < n:
        byte = body[i]
        out.append(byte)
        i += 1
        if byte == 0xFD and prev1 == 0xFF and prev2 == 0xFF:
            if i >= n or body[i] != 0xFD:
                raise ProtocolError(f"FF FF FD at byte {i - 3} of the body is not stuffed")
            i += 1
        prev2, prev1 = prev1, byte
    return bytes(out)


# --- packets -------------------------------------------------------------------------------------

def _check_id(servo_id: int, allow_broadcast: bool = True) -> None:
    if not isinstance(servo_id, int) or not (0 <= servo_id <= MAX_ID or (allow_broadcast and servo_id == BROADCAST_ID)):
        raise ProtocolError(f"servo ID {servo_id!r} outside 0..{MAX_ID}" + (" (or 254 broadcast)" if allow_broadcast else ""))


def _frame(servo_id: int, body: bytes) -> bytes:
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
        _check_id(self.servo_id)
        if not 0 <= self.instruction <= 0xFF or self.instruction == Inst.STATUS:
            raise ProtocolError(f"instruction byte {self.instruction!r} is not an instruction")
        return _frame(self.servo_id, bytes((self.instruction,)) + bytes(self.params))

    @property
    def broadcast(self) -> bool:
        return self.servo_id == BROADCAST_ID


@dataclass(frozen=True, slots=True)
class Status:
    """A status packet: what a servo answers."""

    servo_id: int
    error: int = 0
    params: bytes = b""

    def encode(self) -> bytes:
        _check_id(self.servo_id, allow_broadcast=False)
        if not 0 <= self.error <= 0xFF:
            raise ProtocolError(f"error byte {self.error!r} outside 0..255")
        return _frame(self.servo_id, bytes((Inst.STATUS, self.error)) + bytes(self.params))

    @property
    def alert(self) -> bool:
        return bool(self.error & ALERT_BIT)

    @property
    def error_number(self) -> int:
        return self.error & ERROR_NUMBER_MASK


def wire_time_s(n_bytes: int, baud: int) -> float:
    """Time ``n_bytes`` take on a UART line at ``baud`` (8N1)."""
    return n_bytes * BITS_PER_BYTE_ON_WIRE / baud


def _u16(value: int) -> bytes:
    if not 0 <= value <= 0xFFFF:
        raise ProtocolError(f"value {value!r} does not fit 16 bits")
    return bytes((value & 0xFF, value >> 8))


def _le(data: bytes, offset: int) -> int:
    return data[offset] | (data[offset + 1] << 8)


# --- builders (host side) -----------------------------------------------------------------------

def ping(servo_id: int) -> Instruction:
    _check_id(servo_id)
    return Instruction(servo_id, Inst.PING)


def read(servo_id: int, address: int, length: int) -> Instruction:
    _check_id(servo_id, allow_broadcast=False)
    return Instruction(servo_id, Inst.READ, _u16(address) + _u16(length))


def write(servo_id: int, address: int, data: bytes) -> Instruction:
    _check_id(servo_id)
    return Instruction(servo_id, Inst.WRITE, _u16(address) + bytes(data))


def reg_write(servo_id: int, address: int, data: bytes) -> Instruction:
    _check_id(servo_id)
    return Instruction(servo_id, Inst.REG_WRITE, _u16(address) + bytes(data))


def action(servo_id: int = BROADCAST_ID) -> Instruction:
    _check_id(servo_id)
    return Instruction(servo_id, Inst.ACTION)


def factory_reset(servo_id: int, option: int = FactoryResetOption.ALL) -> Instruction:
    _check_id(servo_id)
    return Instruction(servo_id, Inst.FACTORY_RESET, bytes((int(option),)))


def reboot(servo_id: int) -> Instruction:
    _check_id(servo_id)
    return Instruction(servo_id, Inst.REBOOT)


def sync_read(address: int, length: int, ids: Sequence[int]) -> Instruction:
    for servo_id in ids:
        _check_id(servo_id, allow_broadcast=False)
    if not ids:
        raise ProtocolError("a sync read needs at least one servo ID")
    return Instruction(BROADCAST_ID, Inst.SYNC_READ, _u16(address) + _u16(length) + bytes(ids))


def sync_write(address: int, length: int, items: Iterable[tuple[int, bytes]]) -> Instruction:
    params = bytearray(_u16(address) + _u16(length))
    count = 0
    for servo_id, data in items:
        _check_id(servo_id, allow_broadcast=False)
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
        _check_id(servo_id, allow_broadcast=False)
        params.append(servo_id)
        params += _u16(address) + _u16(length)
    if not params:
        raise ProtocolError("a bulk read needs at least one servo")
    return Instruction(BROADCAST_ID, Inst.BULK_READ, bytes(params))


def bulk_write(items: Iterable[tuple[int, int, bytes]]) -> Instruction:
    """``items``: (servo ID, address, data) per servo."""
    params = bytearray()
    for servo_id, address, data in items:
        _check_id(servo_id, allow_broadcast=False)
        params.append(servo_id)
        params += _u16(address) + _u16(len(data)) + bytes(data)
    if not params:
        raise ProtocolError("a bulk write needs at least one servo")
    return Instruction(BROADCAST_ID, Inst.BULK_WRITE, bytes(params))


# --- builders (servo side) ----------------------------------------------------------------------

def status(servo_id: int, error: int = 0, params: bytes = b"") -> Status:
    return Status(servo_id, error, bytes(params))


def ping_reply(servo_id: int, model_number: int, firmware: int, error: int = 0) -> Status:
    return Status(servo_id, error, _u16(model_number) + bytes((firmware,)))


def decode_ping_reply(reply: Status) -> tuple[int, int]:
    """(model number, firmware version) from a ping's status packet."""
    if len(reply.params) != 3:
        raise ProtocolError(f"ping reply from ID {reply.servo_id} has {len(reply.params)} parameter bytes, not 3")
    return _le(reply.params, 0), reply.params[2]


# --- decoding a received instruction into a typed request ---------------------------------------

class RequestError(ProtocolError):
    """An instruction a servo must refuse; ``error_number`` is what it answers with."""

    def __init__(self, message: str, error_number: ErrorNumber) -> None:
        super().__init__(message)
        self.error_number = error_number


@dataclass(frozen=True, slots=True)
class Ping:
    pass


@dataclass(frozen=True, slots=True)
class Read:
    address: int
    length: int


@dataclass(frozen=True, slots=True)
class Write:
    address: int
    data: bytes


@dataclass(frozen=True, slots=True)
class RegWrite:
    address: int
    data: bytes


@dataclass(frozen=True, slots=True)
class Action:
    pass


@dataclass(frozen=True, slots=True)
class FactoryReset:
    option: int


@dataclass(frozen=True, slots=True)
class Reboot:
    pass


@dataclass(frozen=True, slots=True)
class SyncRead:
    address: int
    length: int
    ids: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class SyncWrite:
    address: int
    length: int
    items: tuple[tuple[int, bytes], ...]


@dataclass(frozen=True, slots=True)
class BulkRead:
    items: tuple[tuple[int, int, int], ...]  # (id, address, length)


@dataclass(frozen=True, slots=True)
class BulkWrite:
    items: tuple[tuple[int, int, bytes], ...]  # (id, address, data)


Request = Ping | Read | Write | RegWrite | Action | FactoryReset | Reboot | SyncRead | SyncWrite | BulkRead | BulkWrite


def _length_error(name: str, params: bytes) -> RequestError:
    return RequestError(f"{name} with {len(params)} parameter bytes", ErrorNumber.DATA_LENGTH)


def decode_request(packet: Instruction) -> Request:
    """The typed request of an instruction packet; ``RequestError`` if a servo must refuse it."""
    p, inst = packet.params, packet.instruction
    if inst == Inst.PING:
        return Ping()
    if inst == Inst.ACTION:
        return Action()
    if inst == Inst.REBOOT:
        return Reboot()
    if inst == Inst.READ:
        if len(p) != 4:
            raise _length_error("read", p)
        return Read(_le(p, 0), _le(p, 2))
    if inst in (Inst.WRITE, Inst.REG_WRITE):
        if len(p) < 3:
            raise _length_error("write", p)
        cls = Write if inst == Inst.WRITE else RegWrite
        return cls(_le(p, 0), bytes(p[2:]))
    if inst == Inst.FACTORY_RESET:
        if len(p) != 1:
            raise _length_error("factory reset", p)
        if p[0] not in (0xFF, 0x01, 0x02):
            raise RequestError(f"factory reset option 0x{p[0]:02X}", ErrorNumber.DATA_RANGE)
        return FactoryReset(p[0])
    if inst == Inst.SYNC_READ:
        if len(p) < 5:
            raise _length_error("sync read", p)
        return SyncRead(_le(p, 0), _le(p, 2), tuple(p[4:]))
    if inst == Inst.SYNC_WRITE:
        if len(p) < 4:
            raise _length_error("sync write", p)
        address, length = _le(p, 0), _le(p, 2)
        rest = p[4:]
        if length == 0 or not rest or len(rest) % (length + 1):
            raise _length_error("sync write", p)
        items = tuple((rest[i], bytes(rest[i + 1:i + 1 + length])) for i in range(0, len(rest), length + 1))
        return SyncWrite(address, length, items)
    if inst == Inst.BULK_READ:
        if not p or len(p) % 5:
            raise _length_error("bulk read", p)
        return BulkRead(tuple((p[i], _le(p, i + 1), _le(p, i + 3)) for i in range(0, len(p), 5)))
    if inst == Inst.BULK_WRITE:
        items = []
        i = 0
        while i < len(p):
            if i + 5 > len(p):
                raise _length_error("bulk write", p)
            length = _le(p, i + 3)
            if length == 0 or i + 5 + length > len(p):
                raise _length_error("bulk write", p)
            items.append((p[i], _le(p, i + 1), bytes(p[i + 5:i + 5 + length])))
            i += 5 + length
        if not items:
            raise _length_error("bulk write", p)
        return BulkWrite(tuple(items))
    raise RequestError(f"instruction 0x{inst:02X} is not supported", ErrorNumber.INSTRUCTION)


# --- decoding frames ----------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class Corrupt:
    """A frame the parser found but could not accept (bad CRC, bad stuffing, malformed status)."""

    servo_id: int
    reason: str
    raw: bytes


Packet = Instruction | Status


def _decode_body(servo_id: int, stuffed: bytes) -> Packet:
    body = unstuff(stuffed)
    if body[0] == Inst.STATUS:
        if len(body) < 2:
            raise ProtocolError(f"status packet from ID {servo_id} has no error byte")
        if servo_id == BROADCAST_ID:
            raise ProtocolError("status packet with the broadcast ID")
        return Status(servo_id, body[1], body[2:])
    return Instruction(servo_id, body[0], body[1:])


def decode_frame(frame: bytes) -> Packet:
    """One complete packet (exactly its bytes) to an ``Instruction`` or ``Status``; ``ProtocolError`` if bad."""
    frame = bytes(frame)
    if len(frame) < FRAME_OVERHEAD + 1:
        raise ProtocolError(f"a packet has at least {FRAME_OVERHEAD + 1} bytes, got {len(frame)}")
    if frame[:4] != HEADER:
        raise ProtocolError(f"bad header {frame[:4].hex(' ')}")
    length = _le(frame, 5)
    if length < 3 or len(frame) != 7 + length:
        raise ProtocolError(f"LEN field {length} does not match a {len(frame)}-byte packet")
    servo_id = frame[4]
    if servo_id > MAX_ID and servo_id != BROADCAST_ID:
        raise ProtocolError(f"servo ID {servo_id} outside 0..{MAX_ID} and not broadcast")
    expected = crc16(frame[:-2])
    got = _le(frame, len(frame) - 2)
    if expected != got:
        raise ProtocolError(f"CRC 0x{got:04X} where 0x{expected:04X} was due")
    return _decode_body(servo_id, frame[7:-2])


class PacketParser:
    """Finds packets in a byte stream. ``feed`` returns what completed; it never raises.

    Returns ``Instruction``, ``Status`` and ``Corrupt`` items in stream order. After garbage, a
    bad CRC or an impossible header, the search restarts one byte after the rejected header, so a
    real packet that begins inside rejected bytes is still found. Counters: ``garbage_bytes``
    (bytes that were part of no packet) and ``corrupt_frames``.
    """

    def __init__(self, max_length: int = MAX_LENGTH) -> None:
        self.max_length = max_length
        self._buf = bytearray()
        self.garbage_bytes = 0
        self.corrupt_frames = 0

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a packet (or for a possible header)."""
        return len(self._buf)

    def line_idle(self) -> list[Packet | Corrupt]:
        """The line went quiet mid-packet: give up the stalled packet, keep what follows it.

        A servo drops a packet whose bytes stop coming (gap over about 1.5 ms); a corrupted LEN
        field would otherwise hold back every packet behind it. Returns packets found behind it.
        """
        out: list[Packet | Corrupt] = []
        try:
            while self._buf:
                self.garbage_bytes += 1
                del self._buf[:1]
                self._scan(out)
        except Exception:  # noqa: BLE001 - never raise; see feed
            self.garbage_bytes += len(self._buf)
            self._buf.clear()
        return out

    def feed(self, data: bytes) -> list[Packet | Corrupt]:
        out: list[Packet | Corrupt] = []
        try:
            self._buf += data
            self._scan(out)
        except Exception:  # noqa: BLE001 - the parser must survive anything; drop what it holds
            self.garbage_bytes += len(self._buf)
            self._buf.clear()
        return out

    def _scan(self, out: list[Packet | Corrupt]) -> None:
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                # Keep a tail that could be the beginning of a header split across reads.
                keep = 0
                for k in (3, 2, 1):
                    if len(buf) >= k and buf[-k:] == HEADER[:k]:
                        keep = k
                        break
                self.garbage_bytes += len(buf) - keep
                del buf[:len(buf) - keep]
                return
            if start:
                self.garbage_bytes += start
                del buf[:start]
            if len(buf) < 7:
                return
            servo_id = buf[4]
            length = buf[5] | (buf[6] << 8)
            if (servo_id > MAX_ID and servo_id != BROADCAST_ID) or length < 3 or length > self.max_length:
                self.garbage_bytes += 1
                del buf[:1]
                continue
            total = 7 + length
            if len(buf) < total:
                return
            frame = bytes(buf[:total])
            expected = crc16(frame[:-2])
            if expected != (frame[-2] | (frame[-1] << 8)):
                out.append(Corrupt(servo_id, "bad CRC", frame))
                self.corrupt_frames += 1
                self.garbage_bytes += 1
                del buf[:1]
                continue
            try:
                packet = _decode_body(servo_id, frame[7:-2])
            except ProtocolError as exc:
                out.append(Corrupt(servo_id, str(exc), frame))
                self.corrupt_frames += 1
                self.garbage_bytes += 1
                del buf[:1]
                continue
            del buf[:total]
            out.append(packet)
