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
    auth = RobotAuth(key, MemoryCounterStore()) if key is not None else RobotAuth(None, insecure=True)
    return LinkServer(handler, auth, clock=clock, log=lambda _: None), handler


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


# Red-team findings (issue 16): every well-formed frame answered, whatever the disk or the handler does.

class FullDisk(MemoryCounterStore):
    def save_counter(self, counter):
        raise OSError(28, "No space left on device")


def test_with_an_unwritable_counter_store_stop_and_status_are_answered_and_acted_on_the_rest_refused():
    from firmware_py.link.server import LinkServer

    handler = RecordingHandler()
    server = LinkServer(handler, RobotAuth(KEY, FullDisk()), log=lambda _: None)
    client = ClientAuth(KEY)
    [stop] = _exchange(server, client, Request("mode", 20, {"mode": "stop"}))
    [status] = _exchange(server, client, Request("status", 21))
    [push] = _exchange(server, client, Request("push", 22, {"design": {}, "force": False}))
    [walk] = _exchange(server, client, Request("mode", 23, {"mode": "walk"}))
    assert stop.ok and status.ok
    assert [r.type for r in handler.seen] == ["mode", "status"] and handler.seen[0].body == {"mode": "stop"}
    for refused in (push, walk):
        assert refused.reason == messages.INTERNAL and "counter could not be stored" in refused.detail
    assert "No space left" in server.stats.to_dict()["counter_store"]


def test_every_reply_fits_one_frame_whatever_the_handler_returns():
    from firmware_py.link.server import LinkServer
    from shared.link.framing import MAX_PAYLOAD

    class Bloated:
        def handle(self, request):
            return {"mode": "walk", "log": ["x" * 300] * 100, "meta": {f"k{i}": i for i in range(3000)},
                    "detail": "y" * 20_000}

    server = LinkServer(Bloated(), RobotAuth(KEY, MemoryCounterStore()), log=lambda _: None)
    client = ClientAuth(KEY)
    counter, payload = client.seal_request(encode_request(Request("status", 30)))
    [out] = server.handle_bytes(b"\x00" + encode_frame(payload))
    [item] = FrameDecoder().feed(out)
    assert len(item) <= MAX_PAYLOAD
    text, authenticated = client.open_reply(item, counter)
    reply = decode_reply(text)
    assert authenticated and reply.ok and reply.body["mode"] == "walk" and reply.body["truncated"] is True


def test_hostile_input_echoed_in_the_stats_is_bounded():
    server, _ = _server()
    msg = encode_request(Request("ping", 31)).replace(b'"ping"', b'"' + b"z" * 7000 + b'"')
    server.handle_bytes(b"\x00" + encode_frame(b"\x00" + msg))
    assert server.stats.refusals == 1 and len(server.stats.to_dict()["last_refusal"]) <= 200


def test_stats_say_whether_the_link_is_authenticated():
    assert _server(KEY)[0].stats.to_dict()["auth"] == "hmac-sha256"
    assert _server()[0].stats.to_dict()["auth"] == "insecure"


def test_an_insecure_server_says_so_when_it_starts():
    from firmware_py.link.server import LinkServer
    from shared.link.transport import PtyTransport

    lines = []
    transport = PtyTransport()
    server = LinkServer(RecordingHandler(), RobotAuth(None, insecure=True), transport, log=lines.append)
    server.start()
    server.stop()
    transport.close()
    assert len(lines) == 1 and "NOT authenticated" in lines[0]
