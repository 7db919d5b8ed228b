"""Who answers at one servo ID: nobody, one servo, or several at once, told apart from the raw bytes.

Commissioning needs this where the driver's ping cannot say it: XL-320s leave the factory all at
ID 1, and two of them on the line answer a ping together. Their replies overlap into bytes that are
no packet (the line is wired-AND), which the SDK reports as a timeout as often as a corrupt reply,
so "nobody there" and "two servos there" would look alike. ``probe_id`` sends one ping and keeps
every byte that comes back within the reply window: nothing, exactly one valid status packet from
that ID, or anything else (``Answer.SEVERAL``: garbled, most likely by a second servo).
"""

from __future__ import annotations

import time
from enum import Enum

from firmware_py.xl320 import protocol as p
from firmware_py.xl320.port import SerialPortHandler

#: A ping reply is 14 bytes; a window for two of them at the slowest rate, plus the port's latency.
_PING_REPLY_BYTES = 14
#: After the first byte, the line counts as quiet once this many byte times pass without another.
_QUIET_BYTES = 30


class Answer(Enum):
    NONE = "none"
    ONE = "one"
    SEVERAL = "several"


def classify_reply(data: bytes, servo_id: int) -> Answer:
    """What ``data`` (every byte received after a ping of ``servo_id``) says about who answered."""
    if not data:
        return Answer.NONE
    if not data.startswith(p.HEADER) or len(data) < p.MIN_STATUS_PACKET:
        return Answer.SEVERAL
    length = data[5] | (data[6] << 8)
    end = 7 + length
    if end != len(data) or data[4] != servo_id or data[7] != p.Inst.STATUS:
        return Answer.SEVERAL
    if p.crc16(data[:end - 2]) != (data[end - 2] | (data[end - 1] << 8)):
        return Answer.SEVERAL
    return Answer.ONE


def probe_id(port: SerialPortHandler, servo_id: int, *, window_s: float | None = None) -> Answer:
    """Ping ``servo_id`` once on ``port`` and classify every byte that comes back."""
    baud = port.baudrate
    byte_s = 10.0 / baud
    if window_s is None:
        window_s = port.timing.timeout_s(2 * _PING_REPLY_BYTES, baud) + 0.005
    packet = p.ping(servo_id).encode()
    with port.lock:
        port.ser.reset_input_buffer()  # a stale reply must not count as this one's
        port.writePort(packet)
        start = time.monotonic()
        end = start + window_s
        data = bytearray()
        last_rx = None
        while True:
            now = time.monotonic()
            limit = end if last_rx is None else min(end, last_rx + max(0.002, _QUIET_BYTES * byte_s))
            if now >= limit:
                break
            port.setPacketTimeoutMillis((limit - now) * 1000.0)
            chunk = port.readPort(64)
            if chunk:
                data += chunk
                last_rx = time.monotonic()
    return classify_reply(bytes(data), servo_id)
