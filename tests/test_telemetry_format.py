"""The telemetry record layouts: round trips in SI units, CDR as their ros2msg schemas say, names, gait ids."""

from __future__ import annotations

import json
import math
import re
import struct

import pytest

from shared import telemetry_format as tf

CDR_SIZES = {"float64": ("d", 8), "float32": ("f", 4), "uint32": ("I", 4), "int16": ("h", 2), "uint8": ("B", 1)}


def _cdr_decode(schema: str, data: bytes) -> dict:
    """A minimal CDR (little-endian) reader driven by the ros2msg text, as Foxglove's would be:
    each field at its natural alignment counted from after the 4-byte encapsulation header."""
    assert data[:4] == tf.CDR_LE_HEADER
    body = data[4:]
    pos = 0
    out = {}
    for line in schema.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        kind, name = line.split()
        m = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", kind)
        base, count = m.group(1), int(m.group(2) or 1)
        code, size = CDR_SIZES[base]
        pos += (-pos) % size
        values = struct.unpack_from(f"<{count}{code}", body, pos)
        pos += size * count
        out[name] = values if m.group(2) else values[0]
    assert pos == len(body), "the record has bytes its schema does not describe"
    return out


def test_tick_round_trips_in_si_units_with_missing_values_kept_missing():
    targets = [0.1, -3.1, 2.9, math.pi, -math.pi + 1e-6, 7.0]
    measured = [0.1002, None, 2.9, None, -1.0, 0.5]
    data = tf.encode_tick(12.345, 99, 0xDEADBEEF, "walk", tf.FLAG_READ, targets, measured, [0.25, -1.0, 1.0, 0, 0.1234, -0.5])
    rec = tf.decode_tick(data)
    assert rec.t_s == 12.345 and rec.tick == 99 and rec.gait_id == 0xDEADBEEF and rec.mode == "walk"
    # Angles are stored wrapped to [-pi, pi) at 1e-4 rad: 7.0 rad comes back as 7.0 - 2 pi.
    wrapped = [(a + math.pi) % (2 * math.pi) - math.pi for a in targets]
    for got, want in zip(rec.target_rad, wrapped):
        assert abs(math.remainder(got - want, 2 * math.pi)) <= 0.6e-4
    assert rec.measured_rad[1] is None and rec.measured_rad[3] is None
    assert rec.measured_rad[0] == pytest.approx(0.1002, abs=1e-4)
    assert rec.speed_cmd == pytest.approx((0.25, -1.0, 1.0, 0.0, 0.1234, -0.5), abs=1e-4)
    stopped = tf.decode_tick(tf.encode_tick(1.0, 1, 0, "stop", 0, None, None, [0.0] * 6))
    assert stopped.mode == "stop" and stopped.target_rad == (None,) * 6 and stopped.measured_rad == (None,) * 6


def test_binary_records_are_the_cdr_encoding_of_their_ros2msg_schemas():
    tick = tf.encode_tick(5.5, 7, 1234, "stand", tf.FLAG_TORQUE | tf.FLAG_FAULT, [0.5] * 6, [-0.25] * 6, [0.5] * 6)
    fields = _cdr_decode(tf.TICK_SCHEMA, tick)
    assert fields["t_s"] == 5.5 and fields["tick"] == 7 and fields["gait_id"] == 1234 and fields["mode"] == 1
    assert fields["flags"] == tf.FLAG_TORQUE | tf.FLAG_FAULT
    assert fields["target_angle_100urad"] == (5000,) * 6 and fields["measured_angle_100urad"] == (-2500,) * 6
    assert fields["speed_cmd_1e4"] == (5000,) * 6
    health = tf.encode_health(2.0, 3, 0x04, True, False, 7.4, 41.5, -0.25)
    assert _cdr_decode(tf.HEALTH_SCHEMA, health) == {
        "t_s": 2.0, "servo_id": 3, "hardware_error_status": 4, "flags": 1,
        "voltage_v": pytest.approx(7.4), "temperature_c": 41.5, "load_ratio": -0.25}
    power = tf.encode_power(3.0, 7.25, 0.5, 3.625)
    assert _cdr_decode(tf.POWER_SCHEMA, power) == {"t_s": 3.0, "voltage_v": 7.25, "current_a": 0.5, "power_w": 3.625}
    assert len(tick) == 58  # the compact layout the bytes-per-minute figure rests on


def test_health_power_and_events_round_trip():
    h = tf.decode_health(tf.encode_health(2.0, 3, 0x04, True, True, 7.4, 41.5, -0.25))
    assert (h.servo_id, h.hardware_error_status, h.alert, h.moving) == (3, 4, True, True)
    assert h.voltage_v == pytest.approx(7.4) and h.load_ratio == -0.25
    p = tf.decode_power(tf.encode_power(3.0, 7.25, 0.5, 3.625))
    assert p == (3.0, 7.25, 0.5, 3.625)
    e = tf.decode_event(tf.encode_event("trial_start", 4.0, trial_id=3, walk=True))
    assert e == {"kind": "trial_start", "t_s": 4.0, "trial_id": 3, "walk": True}
    with pytest.raises(ValueError, match="unknown event kind"):
        tf.encode_event("party", 1.0)
    schema = json.loads(tf.schema_bytes()[tf.EVENT_TOPIC][2])
    assert set(schema["properties"]["kind"]["enum"]) == set(tf.EVENT_KINDS)


def test_records_of_the_wrong_size_or_header_are_refused_by_name():
    with pytest.raises(tf.TelemetryFormatError, match="tick record of 10 bytes"):
        tf.decode_tick(b"\x00" * 10)
    bad = b"\x01\x00\x00\x00" + tf.encode_power(1, 2, 3, 4)[4:]
    with pytest.raises(tf.TelemetryFormatError, match="CDR"):
        tf.decode_power(bad)
    with pytest.raises(tf.TelemetryFormatError):
        tf.decode_event(b"[1, 2]")


def test_gait_ids_are_stable_and_tell_gaits_apart():
    a = {"period_s": 2.0, "duty_factor": 0.42, "slow_start_deg": 0.0, "slow_end_deg": 40.0}
    assert tf.gait_id(a) == tf.gait_id(dict(reversed(list(a.items()))))
    assert tf.gait_id(a) == tf.gait_id({**a, "period_s": 2})
    assert tf.gait_id(a) != tf.gait_id({**a, "duty_factor": 0.43})
    assert re.fullmatch(r"[0-9a-f]{8}", tf.gait_id_text(tf.gait_id(a)))


def test_log_names_carry_sequence_and_trial_and_nothing_else_parses():
    name = tf.LogName(12, 7)
    assert name.name == "rhex-000012-trial7.mcap" and tf.parse_log_name(name.name) == name
    assert tf.parse_log_name("rhex-000013.mcap") == tf.LogName(13, None)
    for bad in ("../rhex-000001.mcap", "/etc/passwd", "rhex-000001.mcap/..", "rhex-1.mcap", "rhex-000001.mcap.part",
                "x" * 100, "rhex-000001-trial.mcap"):
        with pytest.raises(tf.TelemetryFormatError):
            tf.parse_log_name(bad)


@pytest.mark.parametrize("data", [
    b'{"kind": "mode", "t_s": 1.0, "deep": ' + b"[" * 100000 + b"]" * 100000 + b"}",
    b'{"kind": "mode", "t_s": NaN}',
    b'{"kind": "mode", "t_s": Infinity}',
    b'{"kind": "mode", "t_s": true}',
    b"\xff\xfe not text",
])
def test_an_event_record_that_is_not_a_sound_event_is_refused_by_name(data):
    with pytest.raises(tf.TelemetryFormatError, match="event record"):
        tf.decode_event(data)
