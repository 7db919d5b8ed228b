"""Menagerie-style: random designs across the bounds, on every terrain, compile and step with no MuJoCo warnings."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from offboard.sim.model import compile_model
from offboard.sim.plant import RobotPlant
from offboard.sim.trial import TERRAINS
from shared.schema import PARAMETERS, design_from_vector, sweep_is_valid


def random_designs(n: int, seed: int):
    rng = np.random.default_rng(seed)
    # every lower bound, then every upper bound (both keep the slow arc at 40 deg), then random ones
    out = [design_from_vector([p.lower for p in PARAMETERS]), design_from_vector([p.upper for p in PARAMETERS])]
    while len(out) < n:
        v = [float(rng.uniform(p.lower, p.upper)) for p in PARAMETERS]
        if sweep_is_valid(v[2], v[3]):
            out.append(design_from_vector(v))
    return out


@pytest.mark.parametrize("terrain", TERRAINS)
def test_random_designs_step_with_noisy_controls_and_no_warnings(terrain):
    rng = np.random.default_rng(len(terrain))
    for design in random_designs(4, seed=len(terrain)):
        plant = RobotPlant(design, terrain, seed=int(rng.integers(100)))
        mujoco.mj_forward(plant.model, plant.data)
        for _ in range(120):  # 0.6 s of noise around a forward walk
            plant.advance(0.005, list(np.clip(rng.normal(0.3, 0.5, 6) * [1, 1, 1, -1, -1, -1], -1, 1)))
        plant.check_stable()
        counts = {mujoco.mjtWarning(i).name: w.number for i, w in enumerate(plant.data.warning) if w.number}
        assert counts == {}, f"{design.vector()} on {terrain}: {counts}"
        assert np.all(np.isfinite(plant.data.qpos))


def test_home_keyframe_starts_clear_of_every_terrain():
    for terrain in TERRAINS:
        for design in random_designs(3, seed=9):
            model = compile_model(design, terrain)
            data = mujoco.MjData(model)
            mujoco.mj_resetDataKeyframe(model, data, 0)
            mujoco.mj_forward(model, data)
            assert data.ncon == 0, f"{design.vector()} starts in contact on {terrain}"
