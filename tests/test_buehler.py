"""The Buehler clock against an independent re-derivation, and its properties."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.buehler import BuehlerClock, clock_for
from shared.legs import LEGS, TRIPOD_A, TRIPOD_B
from shared.schema import Gait, nominal_gait, sweep_is_valid


def firmware_keyframes(period_s, duty, start_deg, end_deg):
    """The firmware formula written as keyframes of one cycle (local time, angle deg).

    The leg comes round the top at the fast speed and crosses [start, end] at the slow speed with
    the slow phase centred in the cycle; one forward turn per period.
    """
    centre = 0.5 * (start_deg + end_deg)
    t_slow = duty * period_s
    return [
        (0.0, centre - 180.0),
        (0.5 * (period_s - t_slow), start_deg),
        (0.5 * (period_s + t_slow), end_deg),
        (period_s, centre + 180.0),
    ]


def reference_angle_deg(gait: Gait, t_local):
    keys = firmware_keyframes(gait.period_s, gait.duty_factor, gait.slow_start_deg, gait.slow_end_deg)
    for (t0, a0), (t1, a1) in zip(keys, keys[1:]):
        if t0 <= t_local <= t1:
            return a0 + (a1 - a0) * (t_local - t0) / (t1 - t0)
    raise AssertionError("time outside the cycle")


gaits = st.builds(
    Gait,
    period_s=st.floats(0.3, 3.0),
    duty_factor=st.floats(0.1, 0.9),
    slow_start_deg=st.floats(-60.0, 40.0),
    slow_end_deg=st.floats(-20.0, 80.0),
).filter(lambda g: sweep_is_valid(g.slow_start_deg, g.slow_end_deg))


def test_nominal_keyframes_of_the_last_xl320_firmware():
    c = clock_for(nominal_gait())
    # Slow arc 0..40 deg crossed in 0.84 s centred at t = 1.0 s; fast elsewhere.
    assert math.degrees(c.angle(0.29)) == pytest.approx(0.0, abs=1e-9)
    assert math.degrees(c.angle(0.5)) == pytest.approx(20.0)
    assert math.degrees(c.angle(0.71)) == pytest.approx(40.0)
    assert math.degrees(c.slow_rate_rad_s) == pytest.approx(40.0 / 0.84)
    assert math.degrees(c.fast_rate_rad_s) == pytest.approx(320.0 / 1.16)


@settings(max_examples=200, deadline=None)
@given(gaits, st.floats(0.0, 1.0))
def test_matches_the_keyframe_rederivation(gait, u):
    c = clock_for(gait)
    expected = reference_angle_deg(gait, u * gait.period_s)
    assert math.degrees(c.angle(u if u < 1.0 else 0.0)) == pytest.approx(
        expected if u < 1.0 else expected - 360.0, abs=1e-7)


@settings(max_examples=100, deadline=None)
@given(gaits)
def test_exactly_one_forward_turn_per_period(gait):
    c = clock_for(gait)
    for p in (0.0, 0.3, 1.7, 12.25):
        assert c.angle(p + 1.0) - c.angle(p) == pytest.approx(2 * math.pi, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(gaits)
def test_continuous_and_strictly_forward(gait):
    c = clock_for(gait)
    n = 2000
    dp = 2.0 / n
    max_step = max(c.slow_per_cycle, c.fast_per_cycle) * dp
    prev = c.angle(-0.5)
    for k in range(1, n + 1):
        a = c.angle(-0.5 + k * dp)
        assert 0.0 < a - prev <= max_step * (1 + 1e-9) + 1e-12
        prev = a


@settings(max_examples=100, deadline=None)
@given(gaits)
def test_time_in_the_slow_arc_equals_duty_factor_times_period(gait):
    c = clock_for(gait)
    n = 20000
    inside = sum(1 for k in range(n) if c.in_slow_phase((k + 0.5) / n))
    assert inside / n * gait.period_s == pytest.approx(gait.slow_duration_s, abs=2 * gait.period_s / n)
    # and the leg sweeps exactly [start, end] while slow
    assert c.angle(c.phase_slow_start) == pytest.approx(gait.slow_start_rad)
    assert c.angle(c.phase_slow_end) == pytest.approx(gait.slow_end_rad)


@settings(max_examples=100, deadline=None)
@given(gaits, st.floats(0.0, 1.0))
def test_rate_is_the_derivative_of_angle(gait, u):
    c = clock_for(gait)
    h = 1e-7
    # avoid the two corners where the derivative jumps
    if min(abs(u - c.phase_slow_start), abs(u - c.phase_slow_end)) < 1e-5:
        return
    numeric = (c.angle(u + h) - c.angle(u - h)) / (2 * h) / gait.period_s
    assert c.rate(u) == pytest.approx(numeric, rel=1e-5)


def test_tripods_are_half_a_period_apart():
    c = clock_for(nominal_gait())
    assert TRIPOD_A == (1, 3, 5) and TRIPOD_B == (2, 4, 6)
    for t in (0.0, 0.37, 1.3):
        targets = c.targets(t)
        for leg in LEGS:
            a, _ = targets[leg.number - 1]
            assert a == pytest.approx(c.angle(t / c.period_s + leg.phase_offset))
        a1, a2 = targets[0][0], targets[1][0]
        assert c.angle(c.phase_of_angle(a2) - 0.5) == pytest.approx(a1)


@settings(max_examples=200, deadline=None)
@given(gaits, st.floats(-3.0, 3.0))
def test_phase_of_angle_inverts_angle(gait, p):
    c = clock_for(gait)
    assert c.phase_of_angle(c.angle(p)) == pytest.approx(p, abs=1e-9)


@pytest.mark.parametrize("kw", [dict(period_s=0.0), dict(duty_factor=1.0), dict(duty_factor=0.0),
                                dict(slow_end_rad=-1.0)])
def test_invalid_clock_parameters_raise(kw):
    base = dict(period_s=2.0, duty_factor=0.42, slow_start_rad=0.0, slow_end_rad=0.7)
    base.update(kw)
    with pytest.raises(ValueError):
        BuehlerClock(**base)
