"""The wheg's beam model and its hinge chain (pure math, no stepping)."""

from __future__ import annotations

import math

import pytest

from offboard.sim import materials
from offboard.sim.wheg import (
    WhegBeam,
    armatures,
    beam_for,
    castigliano_compliance,
    chain_compliance,
    chord_direction,
    joint_stiffnesses,
    tip_jacobian,
    vertices,
)


def test_nominal_wheg_stiffness_is_the_spec_charts_1_98_n_per_mm_over_six_legs():
    beam = beam_for(58.0, 1.7)
    expected = 2 * 2.8e9 * (0.011 * 0.0017 ** 3 / 12) / (math.pi * 0.029 ** 3)
    assert beam.tip_stiffness_n_per_m == pytest.approx(expected)
    # The XL-320 spec chart's 1.98 N/mm is the robot standing on six legs in parallel.
    assert 6 * beam.tip_stiffness_n_per_m / 1000 == pytest.approx(1.98, rel=0.01)
    # and within 10 % of the XL-330 robot's published 0.3 N/mm for the same leg
    assert beam.tip_stiffness_n_per_m / 1000 == pytest.approx(0.3, rel=0.1)


def test_wheg_mass_is_pla_density_times_arc_volume():
    beam = beam_for(58.0, 1.7)
    assert beam.mass_kg == pytest.approx(1240 * 0.011 * 0.0017 * math.pi * 0.029)


@pytest.mark.parametrize("n_links", [2, 3, 4, 6, 9])
@pytest.mark.parametrize("length_mm,thickness_mm", [(35, 0.8), (58, 1.7), (90, 4.0)])
def test_hinge_stiffness_from_the_jacobian_is_the_uniform_beam_and_reproduces_k(n_links, length_mm, thickness_mm):
    beam = beam_for(length_mm, thickness_mm)
    k = joint_stiffnesses(beam, n_links)
    ds = beam.arc_length_m / n_links
    ei = beam.bending_stiffness_n_m2
    assert k[0] == pytest.approx(2 * ei / ds)               # root: half a segment
    assert k[1:] == pytest.approx([ei / ds] * (n_links - 1))  # interior hinges
    pts = vertices(beam.radius_m, n_links)
    # J2 K_T^-1 J2^T = 1/K along the chord, and the across-chord load matches Castigliano too
    assert chain_compliance(pts, k, chord_direction(pts)) == pytest.approx(1 / beam.tip_stiffness_n_per_m)
    assert chain_compliance(pts, k, (1.0, 0.0)) == pytest.approx(castigliano_compliance(beam, "perpendicular"))


def test_chain_vertices_lie_on_the_semicircle_from_hip_to_tip_bulging_forward():
    pts = vertices(0.029, 6)
    assert pts[0] == pytest.approx((0.0, 0.0))
    assert pts[-1] == pytest.approx((0.0, -0.058), abs=1e-12)
    for x, z in pts:
        assert math.hypot(x, z + 0.029) == pytest.approx(0.029)
        assert x >= -1e-12


def test_tip_jacobian_of_the_root_hinge_is_zero_along_the_chord():
    pts = vertices(0.029, 4)
    jac = tip_jacobian(pts, chord_direction(pts))
    assert jac[0] == pytest.approx(0.0, abs=1e-12)
    assert all(abs(j) > 0 for j in jac[1:])


def test_armature_caps_every_hinge_mode_at_c_over_dt():
    k = joint_stiffnesses(beam_for(35.0, 4.0), 6)
    for stiffness, a in zip(k, armatures(k)):
        assert math.sqrt(stiffness / a) * materials.TIMESTEP_S == pytest.approx(materials.WHEG_MODE_STEP_PRODUCT)


def test_bad_wheg_dimensions_and_link_counts_are_refused():
    with pytest.raises(ValueError, match="thickness_m"):
        WhegBeam(0.058, 0.0)
    with pytest.raises(ValueError, match="at least 2 links"):
        vertices(0.029, 1)
    with pytest.raises(ValueError, match="unknown load direction"):
        castigliano_compliance(beam_for(58, 1.7), "sideways")
