"""The robot's link server without I/O: every frame gets an answer, nothing gets through unchecked."""

from __future__ import annotations

from shared.link import messages
from shared.link.auth import ClientAuth, MemoryCounterStore, RobotAuth
from shared.link.framing import FrameDecoder, encode_frame
from shared.link.messages import Refusal, Request, decode_reply, encode_request

KEY = b"k" * 32


class RecordingHandler:
    def __init__(self):
        self.seen: list[Request] = []

    def handle(self, request):
        self.seen.append(request)
        if request.type == "push":
            raise Refusal(messages.INVALID_DESIGN, "gait out of range",
                          [{"field": "gait.period_s", "value": 9.0, "message": "out of range"}])
        if request.type == "trial_stop":
            raise RuntimeError("handler bug")
        return {"pong": request.id}


def _exchange(server, client_auth, request, tamper=None):
    counter, payload = client_auth.seal_request(encode_request(request))
    wire = b"\x00" + encode_frame(payload)
    if tamper:
        wire = tamper(wire)
    frames = server.handle_bytes(wire)
    replies = []
    for out in frames:
        for item in FrameDecoder().feed(out):
            text, _ = client_auth.open_reply(item, counter)
            replies.append(decode_reply(text))
    return replies


def _server(key=None, clock=lambda: 0.0):
    from firmware_py.link.server import LinkServer

    handler = RecordingHandler()
    return LinkServer(handler, RobotAuth(key, MemoryCounterStore()), clock=clock), handler


def test_ping_is_acknowledged_with_the_request_id():
    server, handler = _server()
    [reply] = _exchange(server, ClientAuth(None), Request("ping", 5))
    assert reply.ok and reply.re == 5 and reply.body == {"pong": 5}
    assert server.stats.acks == 1 and server.stats.last_valid_request_s == 0.0


def test_damaged_frame_gets_a_bad_frame_refusal_and_never_reaches_the_handler():
    server, handler = _server()

    def flip(wire):
        damaged = bytearray(wire)
        damaged[5] ^= 0x10
        return bytes(damaged)

    [reply] = _exchange(server, ClientAuth(None), Request("ping", 6), tamper=flip)
    assert reply.reason == messages.BAD_FRAME and reply.re is None
    assert handler.seen == [] and server.stats.bad_frames == 1


def test_bad_frame_refusals_are_rate_limited():
    now = [0.0]
    server, _ = _server(clock=lambda: now[0])
    noise = b"\x05\x01\x02\x03\x04\x00" * 50
    assert len(server.handle_bytes(noise)) == 1
    now[0] = 1.0
    assert len(server.handle_bytes(noise)) == 1
    assert server.stats.bad_frames == 100


def test_handler_refusal_carries_problems_verbatim():
    server, _ = _server()
    [reply] = _exchange(server, ClientAuth(None), Request("push", 7, {"design": {}, "force": False}))
    assert reply.reason == messages.INVALID_DESIGN and reply.re == 7
    assert reply.problems == [{"field": "gait.period_s", "value": 9.0, "message": "out of range"}]


def test_handler_exception_becomes_an_internal_refusal_and_the_server_goes_on():
    server, _ = _server()
    [reply] = _exchange(server, ClientAuth(None), Request("trial_stop", 8))
    assert reply.reason == messages.INTERNAL and "handler bug" in reply.detail
    [reply] = _exchange(server, ClientAuth(None), Request("ping", 9))
    assert reply.ok


def test_wrong_key_is_refused_plainly_and_never_reaches_the_handler():
    server, handler = _server(KEY)
    [reply] = _exchange(server, ClientAuth(b"x" * 32), Request("ping", 10))
    assert reply.reason == messages.BAD_KEY and handler.seen == []
    [reply] = _exchange(server, ClientAuth(None), Request("ping", 11))
    assert reply.reason == messages.BAD_KEY and handler.seen == []


def test_replay_is_refused_with_an_authenticated_reply_naming_the_highest_counter():
    server, handler = _server(KEY)
    client = ClientAuth(KEY)
    counter, payload = client.seal_request(encode_request(Request("ping", 12)))
    wire = b"\x00" + encode_frame(payload)
    assert len(server.handle_bytes(wire)) == 1
    [out] = server.handle_bytes(wire)
    [item] = FrameDecoder().feed(out)
    text, authenticated = client.open_reply(item, counter)
    reply = decode_reply(text)
    assert authenticated and reply.reason == messages.REPLAY
    assert reply.body["highest_counter"] == counter
    assert len(handler.seen) == 1


def test_unknown_version_is_refused_by_name():
    server, handler = _server()
    msg = encode_request(Request("ping", 13)).replace(b"rhex-link/1", b"rhex-link/7")
    [out] = server.handle_bytes(b"\x00" + encode_frame(b"\x00" + msg))
    [item] = FrameDecoder().feed(out)
    reply = decode_reply(item[1:])
    assert reply.reason == messages.UNKNOWN_VERSION and reply.re == 13 and handler.seen == []
