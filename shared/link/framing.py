"""Frames on a byte stream: COBS encoding, a CRC-32 trailer, a zero byte between frames. Pure.

A frame on the wire is ``COBS(payload + CRC32_LE(payload)) + 00``. COBS removes every zero from the
encoded bytes, so a zero always ends a frame and a receiver that joins mid-stream, or after
garbage, resynchronises at the next zero. The CRC is zlib's CRC-32 (IEEE 802.3) over the payload,
little-endian. Senders may put a zero *before* a frame too: it flushes whatever partial garbage the
receiver holds, and an empty frame is ignored.

``FrameDecoder.feed`` never raises on hostile input: it returns decoded payloads and
``FrameError`` objects (bad COBS, bad CRC, too long) in stream order.
"""

from __future__ import annotations

import zlib

from shared.link.errors import FrameError

DELIMITER = b"\x00"
CRC_BYTES = 4
#: Largest payload a frame may carry; a push is about 400 bytes and a status reply about 2 KB, so this
#: leaves room and bounds the receiver's memory.
MAX_PAYLOAD = 8192
#: Longest encoded frame (COBS adds one byte per 254, plus the code byte).
MAX_ENCODED = MAX_PAYLOAD + CRC_BYTES + (MAX_PAYLOAD + CRC_BYTES) // 254 + 2


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result holds no zero byte."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of ``cobs_encode``; raises ``FrameError`` on a zero byte or a code that overruns."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FrameError("COBS: zero byte inside a frame")
        end = i + code
        if end > n:
            raise FrameError(f"COBS: block of {code - 1} bytes runs past the end of the frame")
        block = data[i + 1:end]
        if 0 in block:
            raise FrameError("COBS: zero byte inside a frame")
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


def crc32(data: bytes) -> int:
    return zlib.crc32(data) & 0xFFFFFFFF


def encode_frame(payload: bytes) -> bytes:
    """The wire bytes of one frame (without a leading delimiter)."""
    if len(payload) > MAX_PAYLOAD:
        raise FrameError(f"payload of {len(payload)} bytes exceeds the {MAX_PAYLOAD}-byte frame limit")
    return cobs_encode(payload + crc32(payload).to_bytes(CRC_BYTES, "little")) + DELIMITER


def decode_frame(encoded: bytes) -> bytes:
    """The payload of one frame's bytes (delimiter stripped); raises ``FrameError``."""
    if len(encoded) > MAX_ENCODED:
        raise FrameError(f"frame of {len(encoded)} bytes exceeds the limit of {MAX_ENCODED}")
    raw = cobs_decode(encoded)
    if len(raw) < CRC_BYTES:
        raise FrameError(f"frame of {len(raw)} bytes is shorter than its CRC")
    payload, trailer = raw[:-CRC_BYTES], raw[-CRC_BYTES:]
    expected = crc32(payload)
    got = int.from_bytes(trailer, "little")
    if got != expected:
        raise FrameError(f"CRC-32 mismatch (frame says {got:08x}, payload gives {expected:08x})")
    return payload


class FrameDecoder:
    """Streaming deframer: feed it bytes as they arrive, get payloads and errors back."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflowed = False

    def feed(self, data: bytes) -> list[bytes | FrameError]:
        out: list[bytes | FrameError] = []
        start = 0
        while True:
            end = data.find(0, start)
            if end < 0:
                self._append(data[start:])
                return out
            self._append(data[start:end])
            if self._overflowed:
                out.append(FrameError(f"frame longer than {MAX_ENCODED} bytes dropped"))
            elif self._buf:
                try:
                    out.append(decode_frame(bytes(self._buf)))
                except FrameError as exc:
                    out.append(exc)
            self._buf.clear()
            self._overflowed = False
            start = end + 1

    def _append(self, chunk: bytes) -> None:
        if self._overflowed or not chunk:
            return
        if len(self._buf) + len(chunk) > MAX_ENCODED:
            self._buf.clear()
            self._overflowed = True
            return
        self._buf += chunk

    @property
    def pending(self) -> int:
        """Bytes held waiting for a delimiter."""
        return len(self._buf)
