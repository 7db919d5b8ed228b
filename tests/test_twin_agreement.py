"""The unmodified runtime walks the twin on simulated time: what it does equals what ``evaluate`` scores.

The robot's ``Runtime`` (its loop, trajectory, controller and the ROBOTIS-SDK driver) runs against
the twin bus in-process (``rhexsim://``) on one fake clock, so there is no bus latency, no
scheduling noise and no power-sensor sampling: the only differences from ``evaluate`` left are
the runtime's own start-up (its phase fit and ramp) and the 10-bit speed register. The real-time
version of this, with processes, ptys and the power sensor, is ``hil/suite/test_twin.py``.
"""

from __future__ import annotations

import pytest

from firmware_py.config import RobotConfig
from firmware_py.runtime.robot import Runtime
from firmware_py.xl320.driver import ServoBus
from hil.serial_handlers.protocol_rhexsim import unregister_bus, url_for
from hil.sim_time import PortTime, SimClock
from hil.twin import TwinBus, TwinWorld
from offboard.sim.trial import evaluate
from shared.schema import nominal_design

WINDOW_S = 4.0


@pytest.fixture
def twin_rig(monkeypatch):
    from hil.serial_handlers import protocol_rhexsim

    clock = SimClock()
    monkeypatch.setattr(protocol_rhexsim, "time", PortTime(clock))
    design = nominal_design()
    world = TwinWorld.from_design(design)
    url = url_for(TwinBus(world, clock=clock))
    driver = ServoBus.open(url)
    config = RobotConfig()
    runtime = Runtime(config, driver, design, clock=clock, sleep=clock.sleep, log=lambda line: None)
    yield clock, world, runtime, 1.0 / config.rate_hz, design
    driver.close()
    unregister_bus(url.split("://", 1)[1])


def test_evaluate_starts_walking_without_a_stumble():
    # The nominal robot walks with under 5 deg of tilt; the trial's first step used to pitch it
    # 31 deg (leg states from the settle carried into the walk sent tripod A backwards).
    m = evaluate(nominal_design(), "flat", 3.0)
    assert m["max_tilt_deg"] < 10.0


def test_the_runtime_walking_the_twin_from_rest_scores_what_evaluate_scores(twin_rig):
    clock, world, runtime, period, design = twin_rig
    runtime.setup("stop")
    for _ in range(40):  # the robot waits, unpowered, in evaluate's settled start pose
        clock.now += period
        runtime.step(clock.now)
    assert world.holding
    runtime._cmd_mode(clock.now, "walk")  # what `rhex-codesign trial` does to a stopped robot
    e0 = world.energy_j
    for _ in range(int(round(WINDOW_S / period))):
        clock.now += period
        runtime.step(clock.now)
    assert runtime.fault is None and runtime.bus_errors == 0
    progress, energy = world.progress_m(), world.energy_j - e0
    reference = evaluate(design, "flat", WINDOW_S)
    assert world.sim_time_s == pytest.approx(WINDOW_S, abs=2 * period)
    assert progress == pytest.approx(reference["distance_m"], rel=0.03)
    assert energy == pytest.approx(reference["energy_j"], rel=0.03)
    assert progress / energy == pytest.approx(reference["efficiency_m_per_j"], rel=0.03)
