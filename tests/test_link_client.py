"""The laptop's link client against an in-process robot server, with an attacker on the wire."""

from __future__ import annotations

import json

import pytest

from firmware_py.link.server import LinkServer
from shared.link import messages
from shared.link.auth import ClientAuth, MemoryCounterStore, RobotAuth, seal
from shared.link.client import LinkClient
from shared.link.errors import RefusedError
from shared.link.framing import DELIMITER, encode_frame
from shared.link.transport import Transport
from shared.schema import SCHEMA_ID

KEY = bytes(range(32))


class Handler:
    def handle(self, request):
        return {"pong": request.id}


class WireWithAttacker(Transport):
    """The laptop's end of a link to ``server``; ``inject`` frames reach the laptop before the robot's reply."""

    description = "test wire"

    def __init__(self, server):
        self.server = server
        self.inbox = b""
        self.inject: list[bytes] = []

    def write(self, data):
        replies = b"".join(self.server.handle_bytes(data))
        self.inbox += b"".join(DELIMITER + encode_frame(f) for f in self.inject) + replies

    def read(self, timeout_s):
        data, self.inbox = self.inbox, b""
        return data

    def close(self):
        pass


def _plain_refusal(reason, body=None, re=None):
    obj = {"proto": messages.PROTOCOL, "schema": SCHEMA_ID, "re": re, "type": "refusal", "reason": reason,
           "detail": "forged", "problems": []}
    if body is not None:
        obj["body"] = body
    return seal(None, 0, 0, json.dumps(obj).encode())


def _rig(key=KEY):
    auth = RobotAuth(key, MemoryCounterStore()) if key else RobotAuth(None, insecure=True)
    server = LinkServer(Handler(), auth, log=lambda _: None)
    wire = WireWithAttacker(server)
    return server, wire, LinkClient(wire, key, timeout_s=0.2)


def test_a_forged_plain_replay_refusal_does_not_move_the_counter_or_lock_the_robot_out():
    server, wire, client = _rig()
    wire.inject = [_plain_refusal(messages.REPLAY, {"highest_counter": 2**64 - 2})]
    assert "pong" in client.ping()
    assert server.auth.highest < 2**62
    wire.inject = []
    assert "pong" in client.status()


def test_a_forged_plain_refusal_naming_the_request_does_not_preempt_the_real_ack():
    server, wire, client = _rig()
    for reason in (messages.FAULT, messages.BAD_KEY, messages.INVALID_DESIGN):
        wire.inject = [_plain_refusal(reason, re=client._next_id), _plain_refusal(reason)]
        assert "pong" in client.ping()


def test_a_genuine_plain_refusal_is_still_reported_once_nothing_authenticated_comes():
    _, wire, client = _rig()
    client.auth = ClientAuth(b"w" * 32)  # the wrong key: the robot can only answer plainly
    with pytest.raises(RefusedError) as info:
        client.ping()
    assert info.value.reason == messages.BAD_KEY and "unauthenticated" in str(info.value)


def test_an_authenticated_replay_refusal_still_moves_the_client_above_the_robots_counter():
    server, _, client = _rig()
    server.auth.highest = server.auth.reserved = 2**60
    assert "pong" in client.ping()
    assert server.auth.highest > 2**60


def test_a_request_too_large_for_one_frame_is_a_clear_error_before_anything_is_sent():
    from shared.link.client import RequestTooLargeError
    from shared.schema import nominal_design

    server, wire, client = _rig()
    big = nominal_design().with_meta(notes="n" * 9000)  # built in code, past the file check
    with pytest.raises(RequestTooLargeError, match="meta") as info:
        client.push(big)
    assert "8192" in str(info.value) and server.stats.frames == 0
