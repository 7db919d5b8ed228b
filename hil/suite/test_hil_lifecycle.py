"""The runtime's life: SIGTERM leaves every servo safe, SIGKILL + restart resumes the last gait, faults stop the legs."""

from __future__ import annotations

import json
import signal
import time

import pytest

from firmware_py.xl320.driver import ServoBus
from hil.suite.harness import start_hardware, start_robot

FAST = {"period_s": 1.2, "duty_factor": 0.45, "slow_start_deg": -5.0, "slow_end_deg": 35.0}


def _servo_registers(bus_path):
    """(moving speed, torque enable) of each servo, read from the bus after the runtime let go."""
    with ServoBus.open(bus_path) as bus:
        return {sid: (bus.read_register(sid, "moving_speed"), bus.read_register(sid, "torque_enable"))
                for sid in range(1, 7)}


def test_sigterm_leaves_every_servo_at_zero_speed_with_torque_off(hardware, tmp_path):
    bot = start_robot(hardware, tmp_path / "state", start_mode="walk")
    time.sleep(1.0)
    status = bot.status()
    assert status["mode"] == "walk" and status["torque_on"]
    bot.service.signal(signal.SIGTERM)
    assert bot.service.wait(10) == 0
    assert "speeds zero, torque off" in bot.log_text
    registers = _servo_registers(hardware.bus_path)
    assert all(speed in (0, 1024) and torque == 0 for speed, torque in registers.values()), registers
    if hardware.simulated:
        last = hardware.telemetry_lines()[-1]["servos"]
        assert all(s["goal_speed_raw"] in (0, 1024) and s["torque_enable"] == 0 for s in last.values())


def test_sigint_is_the_same_as_sigterm(hardware, tmp_path):
    bot = start_robot(hardware, tmp_path / "state", start_mode="stand")
    bot.service.signal(signal.SIGINT)
    assert bot.service.wait(10) == 0
    assert all(torque == 0 for _, torque in _servo_registers(hardware.bus_path).values())


def test_sigkill_then_restart_resumes_the_last_accepted_gait(hardware, tmp_path):
    state = tmp_path / "state"
    bot = start_robot(hardware, state, start_mode="walk")
    path = tmp_path / "fast.json"
    path.write_text(json.dumps({"schema": "rhex-design/1", "gait": FAST}))
    pushed = bot.codesign("push", str(path))
    assert pushed.returncode == 0, pushed.stderr
    bot.service.signal(signal.SIGKILL)
    bot.service.wait(10)
    again = start_robot(hardware, state, start_mode="walk")
    try:
        status = again.status()
        assert status["gait"] == FAST and status["warnings"] == []
        assert "running stored gait" in again.log_text
    finally:
        again.service.stop()


def test_damaged_store_resumes_nominal_with_a_warning(hardware, tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    (state / "design.json").write_text('{"store": "rhex-state/1", "design": {"gait": ')
    bot = start_robot(hardware, state, start_mode="stand")
    try:
        status = bot.status()
        assert status["gait"]["period_s"] == 2.0
        assert any("damaged" in w for w in status["warnings"])
        assert (state / "design.json.damaged").exists()
    finally:
        bot.service.stop()


@pytest.fixture
def faulty_hardware(tmp_path, simulated_only):
    hw = start_hardware(tmp_path / "hw", faults=("lowvolt=6.2+2.5", "silent@4+5"))
    yield hw
    hw.close()


def test_faults_stop_the_legs_and_the_runtime_keeps_answering(faulty_hardware, tmp_path):
    bot = start_robot(faulty_hardware, tmp_path / "state", start_mode="walk")
    try:
        status = bot.wait_for(lambda s: s["fault"] is not None, timeout_s=10)
        assert status["fault"]["kind"] == "battery" and "below 6.6 V" in status["fault"]["detail"]
        assert status["mode"] == "stop" and not status["torque_on"]
        time.sleep(0.3)
        last = faulty_hardware.telemetry_lines()[-1]["servos"]
        assert all(s["goal_speed_raw"] in (0, 1024) and s["torque_enable"] == 0 for s in last.values())
        refused = bot.codesign("mode", "walk")
        assert refused.returncode == 3 and "still below" in refused.stderr
        result = bot.codesign("status", "--json")
        assert result.returncode == 0 and json.loads(result.stdout)["fault"]["kind"] == "battery"
        summary = bot.codesign("status")
        assert summary.returncode == 0 and "fault     battery:" in summary.stdout
    finally:
        bot.service.stop()


def test_silent_servo_is_a_bus_fault_that_stops_the_other_legs(tmp_path, simulated_only):
    hw = start_hardware(tmp_path / "hw", faults=("silent@4+2",))
    try:
        bot = start_robot(hw, tmp_path / "state", start_mode="walk")
        try:
            status = bot.wait_for(lambda s: s["fault"] is not None, timeout_s=10)
            assert status["fault"]["kind"] == "bus" and "servo 4" in status["fault"]["detail"]
            time.sleep(0.3)
            last = hw.telemetry_lines()[-1]["servos"]
            assert all(last[str(i)]["goal_speed_raw"] in (0, 1024) and last[str(i)]["torque_enable"] == 0
                       for i in (1, 2, 3, 5, 6))
        finally:
            bot.service.stop()
    finally:
        hw.close()
