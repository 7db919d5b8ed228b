"""The robot config file: defaults, the shipped example, and clear errors for every mistake."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from firmware_py.config import RobotConfig, load_config, parse_config
from firmware_py.errors import ConfigError


def test_shipped_example_parses_to_the_defaults():
    config = load_config("examples/robot.toml")
    assert replace(config, source=None) == RobotConfig()


def test_legs_take_servo_ids_and_zero_offsets():
    config = parse_config("""
[legs]
front_left = { servo_id = 11, zero_offset_deg = 140.0 }
rear_right = { servo_id = 16 }
""")
    assert config.servo_ids == (11, 2, 3, 4, 5, 16)
    assert math.isclose(config.legs[0].zero_offset_rad, math.radians(140.0))
    assert [leg.mirror_sign for leg in config.legs] == [1, 1, 1, -1, -1, -1]


def test_every_problem_is_named_at_once():
    with pytest.raises(ConfigError) as info:
        parse_config("""
[legs]
front_left = { servo_id = 300, colour = "red" }
fifth_leg = { servo_id = 9 }
[loop]
rate_hz = "fast"
[battery]
min_voltage_v = -1
[whegz]
""", "robot.toml")
    text = str(info.value)
    for fragment in ("robot.toml", "legs.front_left.servo_id: out of range", "legs.front_left.colour: unknown key",
                     "legs.fifth_leg: unknown leg", "loop.rate_hz: must be a number", "battery.min_voltage_v",
                     "[whegz]: unknown section"):
        assert fragment in text


def test_duplicate_servo_ids_are_refused():
    with pytest.raises(ConfigError, match="servo IDs must differ"):
        parse_config("[legs]\nfront_left = { servo_id = 2 }\n")


def test_bad_toml_and_missing_file_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="not valid TOML"):
        parse_config("[robot\nname=")
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    assert isinstance(ConfigError("x"), ValueError)


def test_key_file_is_relative_to_the_config_and_rate_reaches_the_gains(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text('[link]\nkey_file = "secret.key"\nwatchdog_s = 1.5\n[loop]\nrate_hz = 100\n')
    config = load_config(path)
    assert config.key_file == tmp_path.resolve() / "secret.key"
    assert config.link_watchdog_s == 1.5
    assert config.gains.control_rate_hz == 100.0
    assert config.with_rate(250.0).gains.control_rate_hz == 250.0


def test_installed_whegs_are_bounded_like_the_design():
    with pytest.raises(ConfigError, match="whegs.front_wheg_length_mm: out of range"):
        parse_config("[whegs]\nfront_wheg_length_mm = 500\n")
    config = parse_config("[whegs]\nfront_wheg_length_mm = 70\ntolerance_mm = 1.0\n")
    assert config.whegs.front_wheg_length_mm == 70.0 and config.wheg_tolerance_mm == 1.0
