"""The paper's scoring: progress in the initial body frame, power models, efficiency (hand-computed)."""

from __future__ import annotations

import math

import pytest

from offboard.sim.scoring import POWER_MODELS, ScoringError, relative_pose, score

I3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def yaw(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def test_progress_is_measured_along_the_initial_heading():
    # Facing +y at (1, 2): moving 0.5 m along +y and 0.1 m along -x is 0.5 forward, 0.1 to the left.
    translation, rel = relative_pose([1, 2, 0], yaw(90), [0.9, 2.5, 0.0], yaw(120))
    assert translation == pytest.approx([0.5, 0.1, 0.0])
    assert math.degrees(math.atan2(rel[1][0], rel[0][0])) == pytest.approx(30.0)


def test_hand_computed_trial():
    # 10 s, 0.8 m forward while facing +y; 16 J electrical, 4 J mechanical, 3 J signed; 0.425 kg.
    m = score([0, 0, 0.05], yaw(90), [-0.1, 0.8, 0.05], yaw(80), 10.0, 16.0, 4.0, 3.0, 0.425,
              math.radians(12.0), (0, 0, 1))
    assert m["distance_m"] == pytest.approx(0.8)
    assert m["lateral_drift_m"] == pytest.approx(0.1)
    assert m["speed_mps"] == pytest.approx(0.08)
    assert m["mean_power_w"] == pytest.approx(1.6)
    assert m["energy_j"] == pytest.approx(16.0)
    assert m["efficiency_m_per_j"] == pytest.approx(0.08 / 1.6)   # speed / mean power = 0.05 m/J
    assert m["cost_of_transport"] == pytest.approx(16.0 / (0.425 * 9.81 * 0.8))
    assert m["heading_change_deg"] == pytest.approx(-10.0)
    assert m["max_tilt_deg"] == pytest.approx(12.0)
    assert m["fell"] is False and m["flipped"] is False
    assert m["paper_signed_power_w"] == pytest.approx(0.3)
    mech = score([0, 0, 0.05], yaw(90), [-0.1, 0.8, 0.05], yaw(80), 10.0, 16.0, 4.0, 3.0, 0.425, 0.0, (0, 0, 1),
                 power_model="mechanical")
    assert mech["energy_j"] == 4.0 and mech["efficiency_m_per_j"] == pytest.approx(0.2)


def test_paper_power_model_scores_with_the_signed_sum_of_torque_times_speed():
    m = score([0, 0, 0.05], yaw(90), [-0.1, 0.8, 0.05], yaw(80), 10.0, 16.0, 4.0, 3.0, 0.425, 0.0, (0, 0, 1),
              power_model="paper")
    assert m["power_model"] == "paper"
    assert m["energy_j"] == 3.0 and m["mean_power_w"] == pytest.approx(0.3)
    assert m["efficiency_m_per_j"] == pytest.approx(0.8 / 3.0)
    # legs back-driven more than driven: the signed sum cancels below zero and earns nothing
    cancelled = score([0, 0, 0], I3, [0.5, 0, 0], I3, 10.0, 16.0, 4.0, -1.0, 0.425, 0.0, (0, 0, 1), power_model="paper")
    assert cancelled["energy_j"] == -1.0 and cancelled["efficiency_m_per_j"] == 0.0


def test_torque_over_continuous_fraction_is_the_time_share_above_the_rating():
    m = score([0, 0, 0], I3, [0.5, 0, 0], I3, 10.0, 16.0, 4.0, 3.0, 0.425, 0.0, (0, 0, 1),
              torque_over_continuous_s=2.5)
    assert m["torque_over_continuous_fraction"] == pytest.approx(0.25)
    assert score([0, 0, 0], I3, [0.5, 0, 0], I3, 10.0, 16.0, 4.0, 3.0, 0.425, 0.0, (0, 0, 1)
                 )["torque_over_continuous_fraction"] == 0.0


def test_upside_down_is_flipped_and_fell():
    upside_down = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    m = score([0, 0, 0], I3, [0.1, 0, 0], upside_down, 10.0, 5.0, 1.0, 1.0, 0.425, 0.0, (0, 0, 1))
    assert m["flipped"] and m["fell"] and m["final_tilt_deg"] == pytest.approx(180.0)


def test_a_tilt_past_sixty_degrees_is_a_fall_even_if_it_ends_upright():
    m = score([0, 0, 0], I3, [0.1, 0, 0], I3, 10.0, 5.0, 1.0, 1.0, 0.425, math.radians(65), (0, 0, 1))
    assert m["fell"] and not m["flipped"]


def test_going_backwards_gives_negative_efficiency_and_no_cost_of_transport():
    m = score([0, 0, 0], I3, [-0.2, 0, 0], I3, 10.0, 5.0, 1.0, 1.0, 0.425, 0.0, (0, 0, 1))
    assert m["distance_m"] == pytest.approx(-0.2) and m["efficiency_m_per_j"] < 0
    assert m["cost_of_transport"] is None


def test_unknown_power_model_and_zero_duration_are_refused():
    assert POWER_MODELS == ("electrical", "mechanical", "paper")
    with pytest.raises(ScoringError, match="unknown power model 'signed'"):
        score([0, 0, 0], I3, [0, 0, 0], I3, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, (0, 0, 1), power_model="signed")
    with pytest.raises(ValueError, match="positive duration"):
        score([0, 0, 0], I3, [0, 0, 0], I3, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0, (0, 0, 1))
