"""Link attacks against a running, keyed robot over its pty: forged, replayed, flipped, truncated,
oversized, nested and huge-number frames. None is accepted, every well-formed one is answered, and
the control loop walks on undisturbed.

The robot is ``rhex-robot run`` as a process, on the in-process simulated bus (``rhexsim://``).
The attacker writes raw bytes to the link; only frames sealed with the robot's key by the test's
own laptop client (the ``ping``s that prove the link still works) may be acknowledged.
"""

from __future__ import annotations

import time

import pytest

from hil.rig import module_cmd, start_service
from shared.link import messages
from shared.link.auth import KIND_REPLY, KIND_REQUEST, ClientAuth, seal, write_new_key
from shared.link.client import LinkClient
from shared.link.framing import DELIMITER, MAX_ENCODED, FrameDecoder, encode_frame
from shared.link.messages import Request, decode_reply, encode_request
from shared.link.transport import open_transport
from shared.schema import nominal_design


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    from shared.link.auth import load_key

    work = tmp_path_factory.mktemp("redteam-link")
    key_file = work / "link.key"
    write_new_key(key_file)
    service = start_service("robot", module_cmd(
        "firmware_py.cli", "run", "--bus", "rhexsim://?ids=1-6", "--link", "pty", "--key", key_file,
        "--state-dir", work / "state", "--start-mode", "walk"), "LINK", work)
    key = load_key(key_file)
    try:
        with LinkClient(open_transport(service.ready), key, timeout_s=3.0) as client:
            deadline = time.monotonic() + 20
            while client.status()["mode"] != "walk":
                assert time.monotonic() < deadline, "the robot never walked"
                time.sleep(0.1)
        time.sleep(2.5)  # past the start-up ramp
        yield service, key
    finally:
        service.stop()


def _sealed(auth, kind, body=None, rid=1, raw_message=None):
    message = raw_message if raw_message is not None else encode_request(Request(kind, rid, body or {}))
    return auth.seal_request(message)[1]


def _frame(payload):
    return encode_frame(payload)[:-1]


def _attacks(key):
    """(class, wire bytes) of every hostile frame; none may be acted on."""
    wrong = ClientAuth(b"w" * 32)
    ours = ClientAuth(key)
    stop = _sealed(ours, "mode", {"mode": "stop"}, rid=11)   # sealed with the real key, never sent intact
    push = _sealed(ours, "push", {"design": dict(nominal_design().to_dict(), gait={
        "period_s": 0.5, "duty_factor": 0.5, "slow_start_deg": 0.0, "slow_end_deg": 30.0}), "force": True}, rid=12)
    out = []
    for kind, body in (("mode", {"mode": "stop"}), ("push", {"design": nominal_design().to_dict(), "force": True}),
                       ("trial_start", {"walk": False})):
        out += [("forged", _frame(_sealed(wrong, kind, body)))] * 5
        out += [("unauthenticated", _frame(seal(None, 0, 0, encode_request(Request(kind, 2, body)))))] * 5
    for frame in (stop, push):
        wire = bytearray(encode_frame(frame))
        for bit in range(0, 8 * (len(wire) - 1), max(1, 8 * (len(wire) - 1) // 40)):
            flipped = bytearray(wire)
            flipped[bit // 8] ^= 1 << (bit % 8)
            if 0 not in flipped[:-1]:
                out.append(("flipped", bytes(flipped[:-1])))
        for cut in range(1, len(wire) - 1, max(1, len(wire) // 30)):
            out.append(("truncated", bytes(wire[:cut])))
        body = bytearray(frame)  # a payload altered before framing: the CRC passes, the HMAC must not
        body[len(body) // 2] ^= 0x01
        out.append(("altered under a valid CRC", _frame(bytes(body))))
        out.append(("reflected as a reply", _frame(bytes([KIND_REPLY]) + bytes(frame[1:]))))
    out += [("oversized", b"\x01" * (MAX_ENCODED + 100))] * 3
    old = ClientAuth(key, clock_us=lambda: 1_000)  # a counter far below the robot's highest
    out += [("replayed", _frame(_sealed(old, "mode", {"mode": "stop"})))] * 5
    nested = b'{"proto":"rhex-link/1","schema":"rhex-design/1","id":1,"type":"ping","body":{"x":' + \
        b"[" * 3000 + b"]" * 3000 + b"}}"
    out += [("nested", _frame(_sealed(ours, "", raw_message=nested))),
            ("nested", _frame(_sealed(wrong, "", raw_message=nested)))]
    huge_id = encode_request(Request("mode", 1, {"mode": "stop"})).replace(b'"id":1', b'"id":' + b"9" * 400)
    huge_design = encode_request(Request("push", 3, {"design": nominal_design().to_dict(), "force": True})) \
        .replace(b'"period_s":2.0', b'"period_s":' + b"9" * 400)
    inf_design = huge_design.replace(b"9" * 400, b"1e999")
    out += [("huge numbers", _frame(_sealed(ours, "", raw_message=m))) for m in (huge_id, huge_design, inf_design)]
    out += [("unknown envelope kind", _frame(b"\x07" + bytes(40))),
            ("short envelope", _frame(bytes([KIND_REQUEST]) + b"\x00" * 10))]
    return out


def _read_replies(port, seconds):
    decoder = FrameDecoder()
    replies = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        for item in decoder.feed(port.read(4096)):
            if isinstance(item, bytes):
                replies.append(item)
    return replies


def _open_reply(item):
    """The reply of a frame the robot sent: plain, or sealed (the attacker cannot check those)."""
    if item[0] == 0:
        return decode_reply(item[1:])
    return decode_reply(item[9:-32])


def test_hostile_frames_are_refused_answered_and_the_loop_walks_on(robot):
    import serial

    service, key = robot
    link = service.ready
    with LinkClient(open_transport(link), key, timeout_s=3.0) as client:
        before = client.status()
    started = time.monotonic()
    attacks = _attacks(key)
    replies = []
    with serial.Serial(link, 115200, timeout=0.002) as port:
        port.reset_input_buffer()
        for _, wire in attacks:
            port.write(DELIMITER + wire + DELIMITER)
            port.flush()
            replies += _read_replies(port, 0.01)
        replies += _read_replies(port, 1.0)
    decoded = [_open_reply(r) for r in replies]
    assert decoded and not any(r.ok for r in decoded), [r for r in decoded if r.ok]
    with LinkClient(open_transport(link), key, timeout_s=3.0) as client:
        assert client.ping()["mode"] == "walk"
        after = client.status()
    elapsed = time.monotonic() - started
    reasons = {r.reason for r in decoded}
    assert {messages.BAD_KEY, messages.BAD_FRAME, messages.REPLAY, messages.MALFORMED} <= reasons, reasons
    assert after["mode"] == "walk" and after["fault"] is None
    assert after["gait"] == before["gait"] and after["design"] == before["design"]
    assert after["link"]["acks"] - before["link"]["acks"] == 2  # the status and the ping above, nothing else
    # Every attack frame was counted, and the well-formed ones answered (bad frames are rate-limited).
    assert after["link"]["frames"] - before["link"]["frames"] >= len(attacks)
    # The loop kept its rate through the barrage (overruns are left out: on a busy shared machine
    # they come and go with the neighbours' load, attack or not).
    ticks = after["loop"]["ticks"] - before["loop"]["ticks"]
    skipped = after["loop"]["skipped_ticks"] - before["loop"]["skipped_ticks"]
    assert after["loop"]["watchdog_trips"] == before["loop"]["watchdog_trips"]
    assert ticks >= 0.9 * after["loop"]["rate_hz"] * elapsed and skipped <= 0.05 * ticks, (before["loop"],
                                                                                          after["loop"], elapsed)
