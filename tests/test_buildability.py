"""Buildable designs only: the sweep check, validate, the search space and the model's self-collision."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.opt import space
from offboard.opt.methods import make_proposer
from offboard.opt.objectives import get_objective
from shared import buildability
from shared.buildability import MINIRHEX, check, max_wheg_length_mm, problems, sweep_radius_mm
from shared.schema import Design, DesignError, Morphology, nominal_design

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
LONG_FRONT = Morphology(89.0, 58.0, 1.7)


def test_the_nominal_robot_is_buildable():
    assert check(58.0, 58.0, 1.7) == []
    assert problems(nominal_design().morphology) == []


def test_front_whegs_of_89_mm_sweep_through_the_middle_shaft():
    found = check(89.0, 58.0, 1.7)
    assert [(i.wheg, i.part) for i in found] == [("front", "middle shaft")]
    # 65 mm between hips, a 5 mm shaft: the tip circle of 89.85 mm reaches 29.85 mm past it
    assert found[0].gap_mm == pytest.approx(65.0 - 5.0 - sweep_radius_mm(89.0, 1.7))
    (problem,) = problems(LONG_FRONT)
    assert problem.field == "morphology.front_wheg_length_mm" and problem.value == 89.0
    assert "sweep through the middle shaft" in str(problem)


def test_long_back_whegs_are_refused_too_and_the_middle_whegs_meet_nothing():
    assert [i.wheg for i in check(58.0, 70.0, 1.7)] == ["back"]
    assert max_wheg_length_mm("middle", 1.7) == math.inf


def test_the_longest_buildable_wheg_is_the_boundary_of_the_check():
    for thickness in (0.8, 1.7, 4.0):
        longest = max_wheg_length_mm("front", thickness)
        assert longest == pytest.approx(65.0 - MINIRHEX.shaft_radius_mm - MINIRHEX.clearance_mm - thickness / 2)
        assert buildability.is_buildable(longest - 1e-9, 50.0, thickness)
        assert not buildability.is_buildable(longest + 1e-6, 50.0, thickness)


def test_validate_refuses_an_interfering_design_and_accepts_the_nominal(tmp_path):
    path = tmp_path / "long.json"
    path.write_text(Design(nominal_design().gait, LONG_FRONT).to_json())
    r = subprocess.run([str(BIN / "rhex-codesign"), "validate", str(path)], capture_output=True, text=True,
                       timeout=60, cwd=ROOT)
    assert r.returncode == 2
    assert "morphology.front_wheg_length_mm: cannot be built: the front whegs sweep through the middle shaft" in r.stderr
    r = subprocess.run([str(BIN / "rhex-codesign"), "validate", "examples/nominal.json"], capture_output=True,
                       text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0 and "valid design" in r.stdout


def test_the_search_space_refuses_unbuildable_points():
    u = list(space.design_to_unit(Design(nominal_design().gait, LONG_FRONT)))
    assert not space.is_feasible(u)
    with pytest.raises(DesignError, match="cannot be built"):
        space.unit_to_design(u)
    fixed = space.repair(u)
    assert space.is_feasible(fixed)
    assert space.unit_to_values(fixed)[space.FRONT] == pytest.approx(max_wheg_length_mm("front", 1.7), abs=1e-5)


@pytest.mark.parametrize("method", ["random", "cmaes", "bo"])
def test_no_method_ever_proposes_an_unbuildable_design(method):
    from offboard.opt.engine import make_record
    from offboard.opt.synthetic import hartmann_trial

    objective = get_objective("efficiency")
    options = {"num_restarts": 2, "raw_samples": 64, "mc_samples": 32, "maxiter": 10} if method == "bo" else {}
    proposer = make_proposer(method, objective, 3, 30, **({"n_init": 4} | options if method == "bo" else {}))
    for slot in range(0, 12 if method == "bo" else 24, 2):
        for k, suggestion in enumerate(proposer.suggest([slot, slot + 1], [])):
            values = space.unit_to_values(suggestion.x)
            assert buildability.is_buildable(values[space.FRONT], values[space.BACK], values[space.THICKNESS])
            design = space.unit_to_design(suggestion.x)
            outcome = {"metrics": hartmann_trial(design), "error": None}
            proposer.observe(make_record(slot + k, suggestion, design, outcome, objective, {"terrain": "flat"}))


def test_the_model_collides_a_long_front_wheg_with_the_middle_shaft_and_the_nominal_with_nothing():
    from offboard.sim.trial import Walk

    def robot_contacts(design: Design, ticks: int) -> set[tuple[str, str]]:
        walk = Walk(design, "flat")
        walk.settle(0.2)
        model, data = walk.plant.model, walk.plant.data
        found = set()
        for _ in range(ticks):
            walk.tick()
            for c in data.contact[:data.ncon]:
                if model.geom_bodyid[c.geom1] and model.geom_bodyid[c.geom2]:
                    found.add(tuple(sorted((model.geom(c.geom1).name, model.geom(c.geom2).name))))
        return found

    assert robot_contacts(nominal_design(), 400) == set()
    hits = robot_contacts(Design(nominal_design().gait, LONG_FRONT), 400)
    assert any(a.startswith("shaft_2") or b.startswith("shaft_2") for a, b in hits)
    assert any("wheg_1_" in a + b for a, b in hits)
