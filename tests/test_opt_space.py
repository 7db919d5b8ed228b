"""The search space: unit-cube mapping, the slow-arc constraint and the feasible Sobol stream."""

from __future__ import annotations

import random

import pytest

from offboard.opt import space
from shared import buildability
from shared.schema import PARAMETERS, DesignError, nominal_design, sweep_is_valid


def _random_points(n: int, seed: int = 1) -> list[tuple[float, ...]]:
    rng = random.Random(seed)
    return [tuple(rng.random() for _ in range(space.DIM)) for _ in range(n)]


def test_unit_cube_round_trips_the_nominal_design():
    u = space.design_to_unit(nominal_design())
    assert all(0 <= x <= 1 for x in u)
    assert space.unit_to_design(u).vector() == pytest.approx(nominal_design().vector())


def test_unit_corners_are_the_parameter_bounds():
    assert space.unit_to_values([0.0] * space.DIM) == tuple(p.lower for p in PARAMETERS)
    assert space.unit_to_values([1.0] * space.DIM) == tuple(p.upper for p in PARAMETERS)


def test_linear_constraints_agree_with_the_schema_sweep_limits_and_buildability():
    for u in _random_points(4000):
        values = space.unit_to_values(u)
        linear = all(sum(c * u[i] for i, c in zip(idx, coef)) >= rhs
                     for idx, coef, rhs in space.linear_constraints(margin_deg=0.0))
        buildable = buildability.is_buildable(values[space.FRONT], values[space.BACK], values[space.THICKNESS])
        assert linear == (sweep_is_valid(values[space.START], values[space.END]) and buildable)
        assert space.is_feasible(u) == linear


def test_unit_to_design_refuses_a_point_outside_the_slow_arc_limits():
    u = [0.5] * space.DIM
    u[space.START], u[space.END] = 1.0, 0.0  # start 40 deg, end -20 deg
    with pytest.raises(DesignError, match="slow arc"):
        space.unit_to_design(u)


def test_end_band_is_never_empty():
    for u_start in (0.0, 0.25, 0.5, 0.75, 1.0):
        lo, hi = space.end_band(u_start)
        assert 0.0 <= lo < hi <= 1.0


def test_from_box_maps_every_box_point_to_a_feasible_design():
    corners = [tuple(float(b) for b in format(k, "07b")) for k in range(2 ** space.DIM)]
    for v in _random_points(3000) + corners:
        u = space.from_box(v)
        assert space.is_feasible(u)
        space.unit_to_design(u)  # valid for shared.schema too
        assert space.from_box(space.to_box(u)) == pytest.approx(u)


def test_repair_makes_points_feasible_and_leaves_feasible_ones_alone():
    for u in _random_points(3000, seed=2):
        fixed = space.repair(u)
        assert space.is_feasible(fixed)
        if space.is_feasible(u):
            assert fixed == pytest.approx(u)
    assert space.is_feasible(space.repair([2.0, -1.0, 1.0, 0.0, 0.5, 0.5, 0.5]))


def test_feasible_sobol_is_feasible_and_a_function_of_seed_and_index():
    a, b, c = space.FeasibleSobol(3), space.FeasibleSobol(3), space.FeasibleSobol(4)
    pts = a.points(range(150))
    assert all(space.is_feasible(p) for p in pts)
    assert len(set(pts)) == 150
    assert b.point(149) == pts[149] and b.point(0) == pts[0]
    assert c.point(0) != pts[0]
