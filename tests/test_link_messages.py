"""Link messages: versions checked, bodies checked, reasons named."""

from __future__ import annotations

import json

import pytest

from shared.link import messages
from shared.link.errors import MessageError
from shared.link.messages import Request, decode_reply, decode_request, encode_request
from shared.schema import SCHEMA_ID, nominal_design


def _raw(**fields):
    obj = {"proto": messages.PROTOCOL, "schema": SCHEMA_ID, "id": 1, "type": "ping", "body": {}}
    obj.update(fields)
    return json.dumps(obj).encode()


def test_request_round_trips_with_protocol_and_schema_versions():
    req = Request("push", 42, {"design": nominal_design().to_dict(), "force": False})
    data = encode_request(req)
    obj = json.loads(data)
    assert obj["proto"] == "rhex-link/1" and obj["schema"] == SCHEMA_ID
    assert decode_request(data) == req


@pytest.mark.parametrize("fields, reason", [
    ({"proto": "rhex-link/9"}, messages.UNKNOWN_VERSION),
    ({"schema": "rhex-design/2"}, messages.UNKNOWN_VERSION),
    ({"type": "fly"}, messages.UNKNOWN_TYPE),
    ({"id": -1}, messages.MALFORMED),
    ({"id": True}, messages.MALFORMED),
    ({"body": []}, messages.MALFORMED),
    ({"type": "push", "body": {}}, messages.MALFORMED),
    ({"type": "push", "body": {"design": {}, "force": "yes"}}, messages.MALFORMED),
    ({"type": "mode", "body": {"mode": "dance"}}, messages.MALFORMED),
    ({"type": "ping", "body": {"extra": 1}}, messages.MALFORMED),
])
def test_bad_requests_name_their_reason(fields, reason):
    with pytest.raises(MessageError) as info:
        decode_request(_raw(**fields))
    assert info.value.reason == reason


@pytest.mark.parametrize("data", [b"", b"\xff\xfe", b"[1,2]", b'{"proto": NaN}', b"{" * 5000])
def test_undecodable_requests_are_malformed_not_crashes(data):
    with pytest.raises(MessageError) as info:
        decode_request(data)
    assert info.value.reason in (messages.MALFORMED, messages.UNKNOWN_VERSION)


def test_refusal_carries_reason_detail_and_problems():
    data = messages.encode_refusal(3, messages.INVALID_DESIGN, "gait out of range",
                                   [{"field": "gait.period_s", "value": 9.0, "message": "out of range"}])
    reply = decode_reply(data)
    assert not reply.ok and reply.re == 3 and reply.reason == messages.INVALID_DESIGN
    assert reply.problems[0]["field"] == "gait.period_s"


def test_request_id_is_recovered_from_an_otherwise_invalid_request():
    assert messages.request_id_of(_raw(id=77, type="fly")) == 77
    assert messages.request_id_of(b"junk") is None


# Red-team findings (issue 16): nesting and number limits on the link; refusals never echo unbounded input.

def _nested(depth):
    return b'{"proto":"rhex-link/1","schema":"rhex-design/1","id":1,"type":"ping","body":{"x":' + \
        b"[" * depth + b"]" * depth + b"}}"


def test_deeply_nested_request_is_malformed_not_a_recursion_error():
    with pytest.raises(MessageError) as info:
        decode_request(_nested(100_000))
    assert info.value.reason == messages.MALFORMED and "nested deeper" in info.value.detail
    assert messages.request_id_of(_nested(100_000)) is None


def test_deeply_nested_reply_is_malformed_on_the_laptop_too():
    reply = b'{"proto":"rhex-link/1","schema":"rhex-design/1","re":1,"type":"ack","body":{"x":' + \
        b"[" * 100_000 + b"]" * 100_000 + b"}}"
    with pytest.raises(MessageError) as info:
        decode_reply(reply)
    assert info.value.reason == messages.MALFORMED


@pytest.mark.parametrize("literal", ["9" * 400, "-" + "9" * 30, "1e999"])
def test_huge_request_id_is_malformed_naming_the_field(literal):
    data = _raw().replace(b'"id": 1', b'"id": ' + literal.encode())
    with pytest.raises(MessageError) as info:
        decode_request(data)
    assert info.value.reason == messages.MALFORMED and "id" in info.value.detail
    assert len(info.value.detail) < 300


def test_a_pushed_designs_huge_number_is_left_for_the_design_check_to_name():
    design = nominal_design().to_json(indent=None).replace('"period_s": 2.0', '"period_s": ' + "9" * 400)
    data = _raw(type="push").replace(b'"body": {}', b'"body": {"design": ' + design.encode() + b"}")
    request = decode_request(data)
    from firmware_py.runtime.acceptance import accept_design
    from shared.link.messages import Refusal
    from shared.schema import nominal_morphology

    with pytest.raises(Refusal) as info:
        accept_design(request.body["design"], nominal_morphology(), 0.5, False)
    assert info.value.reason == messages.INVALID_DESIGN
    assert [p["field"] for p in info.value.problems] == ["gait.period_s"]


def test_refusals_echoing_hostile_input_stay_short():
    with pytest.raises(MessageError) as info:
        decode_request(_raw(type="x" * 7000))
    refusal = messages.encode_refusal(1, info.value.reason, info.value.detail)
    assert len(refusal) < 1000
    problems = [{"field": "f" * 5000, "value": "v" * 5000, "message": "m" * 5000}] * 50
    assert len(messages.encode_refusal(1, messages.INVALID_DESIGN, "d" * 9000, problems)) < 5000
