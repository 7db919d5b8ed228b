"""Protocol 2.0, the host's side (``firmware_py.xl320.protocol``): published vectors, the SDK's bytes, stuffing."""

from __future__ import annotations

import pytest

from firmware_py.xl320 import protocol as p
from firmware_py.xl320.errors import ProtocolError

# --- published vectors (ROBOTIS e-manual, Protocol 2.0 page) ---------------------------------

def test_crc16_buypass_check_value():
    assert p.crc16(b"123456789") == 0xFEE8


def test_ping_id1_matches_the_manual():
    assert p.ping(1).encode() == bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")


def test_broadcast_ping_crc_matches_the_manual():
    assert p.ping(p.BROADCAST_ID).encode()[-2:] == bytes.fromhex("31 42")


def test_frames_match_the_robotis_sdk_byte_for_byte():
    import dynamixel_sdk as sdk

    class Capture:
        is_using = False

        def clearPort(self):  # noqa: N802
            pass

        def writePort(self, packet):  # noqa: N802
            self.sent = bytes(packet)
            return len(packet)

    ph = sdk.PacketHandler(2.0)
    port = Capture()
    ph.writeTxOnly(port, 3, 32, 2, [0xFF, 0x03])
    assert port.sent == p.write(3, 32, b"\xff\x03").encode()
    ph.syncWriteTxOnly(port, 32, 2, [1, 0x10, 0x04, 2, 0xFF, 0xFF], 6)
    assert port.sent == p.sync_write(32, 2, [(1, b"\x10\x04"), (2, b"\xff\xff")]).encode()
    ph.regWriteTxOnly(port, 1, 24, 1, [1])
    assert port.sent == p.reg_write(1, 24, b"\x01").encode()


# --- byte stuffing -------------------------------------------------------------------------

def test_payload_with_ff_ff_fd_is_stuffed_and_len_counts_the_extra_byte():
    data = bytes.fromhex("FF FF FD 01")
    frame = p.write(1, 30, data).encode()
    # body = 03 1E 00 FF FF FD FD 01: one FD inserted, LEN counts it, the CRC covers it
    assert frame[7:-2] == bytes.fromhex("03 1E 00 FF FF FD FD 01")
    assert frame[5] | (frame[6] << 8) == 1 + 2 + len(data) + 1 + 2
    assert p.crc16(frame[:-2]) == frame[-2] | frame[-1] << 8


def test_stuffing_handles_overlapping_patterns():
    assert p.stuff(b"\xff\xff\xfd\xfd") == b"\xff\xff\xfd\xfd\xfd"
    assert p.stuff(b"\xff\xff\xff\xfd") == b"\xff\xff\xff\xfd\xfd"
    assert p.stuff(b"\x01\x02") == b"\x01\x02"


def test_status_values_split_the_error_byte():
    reply = p.Status(1, 0x80 | p.ErrorNumber.DATA_RANGE)
    assert reply.alert and reply.error_number == p.ErrorNumber.DATA_RANGE
    assert p.decode_ping_reply(p.Status(1, 0, bytes.fromhex("5E 01 1D"))) == (350, 0x1D)
    with pytest.raises(ProtocolError):
        p.decode_ping_reply(p.Status(1, 0, b"\x5e\x01"))


def test_builders_refuse_impossible_arguments():
    with pytest.raises(ProtocolError):
        p.read(p.BROADCAST_ID, 37, 2)
    with pytest.raises(ProtocolError):
        p.ping(253)
    with pytest.raises(ProtocolError):
        p.sync_write(32, 2, [(1, b"\x00")])
    with pytest.raises(ProtocolError):
        p.sync_read(37, 2, [])
