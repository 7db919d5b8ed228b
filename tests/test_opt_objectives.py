"""Objectives: reading metrics, failures, Pareto fronts and hypervolume."""

from __future__ import annotations

import math

import pytest

from offboard.opt.objectives import (
    dominates,
    get_objective,
    hypervolume_2d,
    impute_failures,
    knee_index,
    pareto_indices,
)


def test_objectives_read_the_simulator_metric_names():
    metrics = {"efficiency_m_per_j": 0.05, "speed_mps": 0.2, "fell": True}
    assert get_objective("efficiency").values(metrics) == (0.05,)
    assert get_objective("speed").values(metrics) == (0.2,)
    assert get_objective("pareto").values(metrics) == (0.2, 0.05)


@pytest.mark.parametrize("bad, message", [
    ({"speed_mps": 0.1}, "missing"),
    ({"efficiency_m_per_j": math.nan}, "not finite"),
    ({"efficiency_m_per_j": math.inf}, "not finite"),
    ({"efficiency_m_per_j": True}, "not a number"),
    ({"efficiency_m_per_j": "0.1"}, "not a number"),
])
def test_a_missing_or_non_finite_objective_is_refused_by_name(bad, message):
    with pytest.raises(ValueError, match=message):
        get_objective("efficiency").values(bad)


def test_unknown_objective_names_the_choices():
    with pytest.raises(ValueError, match="efficiency, speed, pareto"):
        get_objective("fastest")


def test_failures_take_the_worst_observed_value_per_objective():
    assert impute_failures([None, (1.0, 5.0), None, (3.0, 2.0)]) == [(1.0, 2.0), (1.0, 5.0), (1.0, 2.0), (3.0, 2.0)]
    assert impute_failures([None, None]) == [None, None]


def test_pareto_front_and_hypervolume():
    pts = [(1.0, 3.0), (2.0, 2.0), (3.0, 1.0), (1.5, 1.5), (2.0, 2.0), (-1.0, 4.0)]
    assert pareto_indices(pts) == [0, 1, 2, 5]
    assert dominates((2.0, 2.0), (1.5, 1.5)) and not dominates((2.0, 2.0), (2.0, 2.0))
    # Union of [0,1]x[0,3], [0,2]x[0,2], [0,3]x[0,1]; the point with negative speed adds nothing.
    assert hypervolume_2d(pts, (0.0, 0.0)) == pytest.approx(6.0)
    assert hypervolume_2d([], (0.0, 0.0)) == 0.0


def test_knee_is_the_balanced_front_point():
    pts = [(1.0, 3.0), (2.0, 2.0), (3.0, 1.0), (0.5, 0.5)]
    assert knee_index(pts) == 1


def test_the_low_tail_is_clipped_for_the_model_keeping_ranks():
    from offboard.opt.objectives import clip_low_tail

    values = [(0.05,), (0.06,), (0.07,), (0.08,), (-0.5,)]
    clipped = clip_low_tail(values)
    assert [v[0] for v in clipped] == pytest.approx([0.05, 0.06, 0.07, 0.08, 0.04])  # floor 0.06 - (0.08 - 0.06)
    symmetric = [(0.0, 1.0), (1.0, 0.0), (0.5, 0.5)]
    assert clip_low_tail(symmetric) == symmetric
