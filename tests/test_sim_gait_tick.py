"""shared.gait_tick: the runtime's control tick in the servo frame, as the trial and the robot run it."""

from __future__ import annotations

import math

import pytest

from shared.buehler import clock_for
from shared.gait_tick import DEFAULT_MOUNTS, GaitController, LegMount, default_mounts, servo_commands
from shared.leg_control import DEFAULT_GAINS, LegState, leg_command
from shared.legs import LEGS
from shared.schema import nominal_gait
from shared.xl320_units import DEFAULT_ZERO_OFFSET_RAD, leg_to_servo_angle


def test_each_leg_gets_leg_command_of_its_leg_frame_reading_mirrored_to_the_servo():
    clock = clock_for(nominal_gait())
    targets = clock.targets(0.37)
    legs_rad = [t - 0.05 * (i + 1) for i, (t, _) in enumerate(targets)]
    readings = [leg_to_servo_angle(a, leg.mirror_sign, DEFAULT_ZERO_OFFSET_RAD) for a, leg in zip(legs_rad, LEGS)]
    ratios, states = servo_commands(targets, readings, [LegState()] * 6)
    for (target, rate), a, leg, mount, ratio in zip(targets, legs_rad, LEGS, DEFAULT_MOUNTS, ratios):
        expected, _ = leg_command(target, rate, math.remainder(a, 2 * math.pi), mount.dead_zone_centre_leg_rad,
                                  DEFAULT_GAINS.kp_walk_per_s, LegState())
        assert ratio == pytest.approx(leg.mirror_sign * expected)
    # forward walking: left servos turn toward increasing position, right ones the other way
    assert all(r > 0 for r in ratios[:3]) and all(r < 0 for r in ratios[3:])
    assert all(s.recovering == 0 for s in states)


def test_a_blind_reading_runs_that_leg_open_loop_in_its_direction():
    clock = clock_for(nominal_gait())
    ratios, states = servo_commands(clock.targets(0.0), [None] * 6, [LegState(last_direction=1)] * 6)
    assert [s.recovering for s in states] == [1] * 6
    assert all(r > 0 for r in ratios[:3]) and all(r < 0 for r in ratios[3:])


def test_zero_offsets_shift_the_servo_frame_only():
    offsets = [DEFAULT_ZERO_OFFSET_RAD + 0.1 * i for i in range(6)]
    mounts = default_mounts(offsets)
    targets = clock_for(nominal_gait()).targets(1.1)
    readings = [leg_to_servo_angle(t, m.mirror_sign, m.zero_offset_rad) for (t, _), m in zip(targets, mounts)]
    ratios, _ = servo_commands(targets, readings, [LegState()] * 6, mounts)
    # on the trajectory exactly: only the feed-forward remains
    for (_, rate), m, r in zip(targets, mounts, ratios):
        assert r == pytest.approx(m.mirror_sign * rate / DEFAULT_GAINS.full_speed_rad_s)


def test_controller_hold_uses_the_stand_gain_and_no_feed_forward():
    c = GaitController(nominal_gait())
    targets = c.clock.targets(0.0)
    readings = [leg_to_servo_angle(t + 0.1, leg.mirror_sign, DEFAULT_ZERO_OFFSET_RAD) for (t, _), leg in zip(targets, LEGS)]
    ratios = c.hold(readings)
    for r, leg in zip(ratios, LEGS):
        assert r == pytest.approx(leg.mirror_sign * DEFAULT_GAINS.kp_stand_per_s * -0.1 / DEFAULT_GAINS.full_speed_rad_s)
    assert c.tick_s == pytest.approx(0.005)


def test_bad_mounts_and_lengths_are_refused():
    with pytest.raises(ValueError, match="mirror_sign"):
        LegMount(1, 0)
    with pytest.raises(ValueError, match="6 zero offsets"):
        default_mounts([0.0] * 5)
    with pytest.raises(ValueError, match="one entry per leg"):
        servo_commands([(0.0, 0.0)] * 6, [None] * 5, [LegState()] * 6)


def test_the_tick_maps_readings_exactly_as_the_device_edge_does():
    import random

    from shared.xl320_units import servo_to_leg_angle

    rnd = random.Random(5)
    clock = clock_for(nominal_gait())
    for _ in range(200):
        mounts = default_mounts([rnd.uniform(0, 2 * math.pi) for _ in range(6)])
        readings = [rnd.uniform(0, math.radians(300)) for _ in range(6)]
        targets = clock.targets(rnd.uniform(0, 20))
        states = [LegState(rnd.choice([0, 1, -1]), rnd.choice([1, -1])) for _ in range(6)]
        ratios, new = servo_commands(targets, readings, states, mounts)
        for (t, rate), r, st, m, ratio, ns in zip(targets, readings, states, mounts, ratios, new):
            expected = leg_command(t, rate, servo_to_leg_angle(r, m.mirror_sign, m.zero_offset_rad),
                                   m.dead_zone_centre_leg_rad, DEFAULT_GAINS.kp_walk_per_s, st)
            assert (ratio, ns) == (m.mirror_sign * expected[0], expected[1])
