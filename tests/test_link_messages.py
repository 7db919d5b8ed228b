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
