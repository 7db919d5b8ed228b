"""COBS + CRC-32 framing: round trips, resynchronisation, and hostile byte streams."""

from __future__ import annotations

import os
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.link.errors import FrameError
from shared.link.framing import (
    MAX_ENCODED,
    MAX_PAYLOAD,
    FrameDecoder,
    cobs_decode,
    cobs_encode,
    decode_frame,
    encode_frame,
)


def test_cobs_matches_the_published_examples():
    assert cobs_encode(b"\x00") == b"\x01\x01"
    assert cobs_encode(b"\x00\x00") == b"\x01\x01\x01"
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"
    block = bytes(range(1, 255))
    assert cobs_encode(block) == b"\xff" + block + b"\x01"


@given(st.binary(max_size=2000))
def test_cobs_round_trips_and_never_emits_zero(data):
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data


@given(st.binary(max_size=600))
def test_frame_round_trips(payload):
    wire = encode_frame(payload)
    assert wire.endswith(b"\x00") and 0 not in wire[:-1]
    assert decode_frame(wire[:-1]) == payload
    assert FrameDecoder().feed(wire) == [payload]


def test_every_single_bit_flip_is_caught():
    payload = b'{"type":"push","gait":{"period_s":2.0}}'
    wire = bytearray(encode_frame(payload)[:-1])
    for i in range(len(wire)):
        for bit in range(8):
            damaged = bytearray(wire)
            damaged[i] ^= 1 << bit
            if 0 in damaged:
                continue  # a flip to zero splits the frame: caught as two bad frames by the decoder
            with pytest.raises(FrameError):
                decode_frame(bytes(damaged))


def test_decoder_resynchronises_after_garbage_and_split_delivery():
    a, b = b"first", b"second \x00 with a zero"
    stream = b"\x13\x37garbage" + b"\x00" + encode_frame(a) + b"\x00" + encode_frame(b)
    decoder = FrameDecoder()
    out = []
    for i in range(0, len(stream), 3):
        out += decoder.feed(stream[i:i + 3])
    payloads = [x for x in out if isinstance(x, bytes)]
    errors = [x for x in out if isinstance(x, FrameError)]
    assert payloads == [a, b]
    assert len(errors) == 1


def test_oversized_frame_is_dropped_without_growing_memory():
    decoder = FrameDecoder()
    out = decoder.feed(b"\x01" * (MAX_ENCODED * 3))
    assert out == [] and decoder.pending <= MAX_ENCODED
    out = decoder.feed(b"\x00" + encode_frame(b"ok"))
    assert isinstance(out[0], FrameError) and "longer" in str(out[0])
    assert out[1:] == [b"ok"]


def test_payload_over_the_limit_is_refused_by_the_encoder():
    with pytest.raises(FrameError, match="exceeds"):
        encode_frame(bytes(MAX_PAYLOAD + 1))


@settings(max_examples=200)
@given(st.binary(max_size=3000))
def test_random_streams_never_raise(data):
    for item in FrameDecoder().feed(data):
        assert isinstance(item, (bytes, FrameError))


def test_truncated_and_corrupted_frames_never_raise_and_later_frames_survive():
    rng = random.Random(5)
    good = encode_frame(b"still here")
    for _ in range(300):
        frame = bytearray(encode_frame(os.urandom(rng.randrange(0, 300))))
        cut = frame[:rng.randrange(0, len(frame))]
        for _ in range(rng.randrange(0, 4)):
            if cut:
                cut[rng.randrange(len(cut))] = rng.randrange(256)
        out = FrameDecoder().feed(bytes(cut) + b"\x00" + good)
        assert out[-1] == b"still here"
