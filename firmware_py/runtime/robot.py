"""The robot runtime: the fixed-rate control loop, its modes, safety stops, and the link's requests.

One ``Runtime`` owns the servo bus. Its loop (``run``, in the main thread) ticks at the configured
rate on absolute deadlines (``timing.FixedRateTimer``). Each tick in walk or stand mode is one
sync read of the six positions, the shared controller (``shared.gait_tick.servo_commands``: the
same functions the simulator runs, at the same rate) and one sync write of the six speeds; every
``health_every_ticks`` ticks one servo's voltage, temperature and error status are read as well
(round robin), so the fast path stays two bus exchanges.

Modes: ``walk`` (the Buehler clock, entered through a start-up ramp from wherever the legs are,
new gaits switched at a cycle boundary; see ``trajectory``), ``stand`` (hold ``stand_pose`` with
the stand gain), ``stop`` (zero speeds, torque off).

Safety: a servo alert or hardware error, more than ``max_bus_failures`` consecutive failed
exchanges, a battery under its limit (power sensor or servos, debounced), or the link watchdog
latch a fault: zero speeds, torque off, mode stop, reason kept. The loop keeps ticking and the
link keeps answering. A ``mode walk``/``stand`` request clears the fault if its cause has gone
(servos with a hardware error are rebooted first). A stalled loop is covered by
``safety.StallWatchdog``.

Link requests arrive on the link thread (``handle``). Validation and the atomic store happen
there; anything that changes what the legs do is handed to the loop thread and answered when the
loop has done it, so the loop never blocks on the link and never misses a tick for a push.
"""

from __future__ import annotations

import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from firmware_py.config import RobotConfig
from firmware_py.errors import BusError, RobotError
from firmware_py.runtime.acceptance import accept_design
from firmware_py.runtime.safety import BatteryMonitor, Fault, StallWatchdog
from firmware_py.runtime.timing import FixedRateTimer, percentile
from firmware_py.runtime.trajectory import Trajectory
from firmware_py.xl320.errors import ServoAlertError
from shared.gait_tick import default_mounts, servo_commands
from shared.leg_control import LegState
from shared.link import messages
from shared.link.messages import Refusal, Request
from shared.schema import Design
from shared.xl320_units import servo_to_leg_angle

COMMAND_TIMEOUT_S = 2.0
#: How long start-up keeps trying to put the servos in wheel mode before latching a bus fault.
SETUP_RETRY_S = 3.0
#: Clearing a servo fault reboots servos (up to a second each).
RECOVERY_TIMEOUT_S = 10.0
STOP_ATTEMPTS = 3
FAULT_HISTORY = 20
WORK_WINDOW = 2000


@dataclass
class _Command:
    name: str
    args: tuple[Any, ...]
    done: threading.Event = field(default_factory=threading.Event)
    result: Any = None
    error: BaseException | None = None


class Runtime:
    def __init__(self, config: RobotConfig, bus: Any, design: Design, *, store: Any = None, sampler: Any = None,
                 warnings: list[str] | None = None, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, log: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.bus = bus
        self.design = design
        self.store = store
        self.sampler = sampler
        self.warnings = list(warnings or [])
        self.clock = clock
        self._sleep = sleep
        self.log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.ids = config.servo_ids
        self.mounts = default_mounts(config.zero_offsets_rad)
        self.gains = config.gains
        self.timer = FixedRateTimer(config.rate_hz, clock, sleep)
        self.trajectory = Trajectory(design.gait, config.start_ramp_s, config.switch_blend_s)
        self.battery = BatteryMonitor(config.battery_min_v, config.battery_debounce_s)
        self.watchdog = StallWatchdog(config.stall_periods / config.rate_hz, self._watchdog_stop, clock, self.log)
        self.link_stats: Any = None          # the link server's stats, for the link watchdog and status
        self.mode = "stop"
        self.fault: Fault | None = None
        self.fault_history: list[Fault] = []
        self.states = [LegState() for _ in self.ids]
        self.readings: list[float | None] = [None] * len(self.ids)
        self.servo_health: dict[int, dict[str, Any]] = {}
        self.bus_errors = 0
        self.consecutive_bus_failures = 0
        self.last_bus_error = ""
        self.torque_on = False
        self.started_s = clock()
        self._walk_since_s = 0.0
        self._health_index = 0
        self._tick_count = 0
        self._commands: queue.SimpleQueue[_Command] = queue.SimpleQueue()
        self._shutdown = threading.Event()
        self._trial_prev_mode: str | None = None
        self._last_power_reading: Any = None
        self._stand_targets = [(config.stand_pose_rad, 0.0)] * len(self.ids)
        self._work_s = [0.0] * WORK_WINDOW
        self._cpu_s = [0.0] * WORK_WINDOW
        self._work_n = 0

    # ------------------------------------------------------------------ the loop (main thread)

    def run(self, start_mode: str | None = None, max_ticks: int | None = None) -> bool:
        """Run until ``request_shutdown``; then zero speeds and torque off. True if the servos took it."""
        self.setup(start_mode or self.config.start_mode)
        self.watchdog.start()
        try:
            while not self._shutdown.is_set():
                t = self.timer.wait()
                self.step(t)
                if max_ticks is not None and self._tick_count >= max_ticks:
                    break
        finally:
            self.watchdog.stop()
            safe = self.safe_stop()
            self._fail_pending_commands()
        return safe

    def request_shutdown(self) -> None:
        """Ask the loop to end (safe from a signal handler or another thread)."""
        self._shutdown.set()

    def setup(self, start_mode: str) -> None:
        """Put the servos in wheel mode and enter ``start_mode``; a failure latches a bus fault."""
        deadline = self.clock() + SETUP_RETRY_S
        while True:
            t = self.clock()
            try:
                self._configure()
                break
            except BusError as exc:
                # Servos boot a little after the companion computer at power-up, and a busy
                # computer can miss a reply: try again for a while before calling it a fault.
                if t >= deadline or self._shutdown.is_set():
                    self._latch("bus", f"servo setup failed: {exc}", t)
                    return
                self.log(f"servo setup: {exc}; retrying")
                self._sleep(0.1)
        if start_mode != "stop":
            try:
                self._enter(start_mode, t)
            except (BusError, Refusal) as exc:
                self._latch("bus", f"could not enter {start_mode}: {exc}", t)

    def step(self, t: float) -> None:
        """One tick at nominal time ``t`` (the deadline it was scheduled for)."""
        wall0 = time.perf_counter()
        cpu0 = time.thread_time()
        self._tick_count += 1
        self._run_commands(t)
        if self.watchdog.consume_trip():
            self._after_stall(t)
        self._check_power(t)
        if self.mode == "walk" or self.mode == "stand":
            self._control(t)
        if self._tick_count % self.config.health_every_ticks == 0:
            self._read_health(t)
        self._check_link_watchdog(t)
        self.watchdog.kick(self.clock())
        i = self._work_n % WORK_WINDOW
        self._work_s[i] = time.perf_counter() - wall0
        self._cpu_s[i] = time.thread_time() - cpu0
        self._work_n += 1

    def _control(self, t: float) -> None:
        try:
            readings = self.bus.read_positions(self.ids)
        except BusError as exc:
            self._bus_failure(exc, t)
            return
        if isinstance(readings, dict):
            readings = [readings.get(i) for i in self.ids]
        self.readings = list(readings)
        alerted = self._alerted()
        if alerted:
            self._servo_alert(alerted, t)
            return
        if self.mode == "walk":
            targets = self.trajectory.targets(t)
            kp = self.gains.kp_walk_per_s
        else:
            targets = self._stand_targets
            kp = self.gains.kp_stand_per_s
        ratios, self.states = servo_commands(targets, self.readings, self.states, self.mounts, kp, self.gains)
        try:
            self.bus.write_speeds(dict(zip(self.ids, ratios)))
        except BusError as exc:
            self._bus_failure(exc, t)
            return
        self.consecutive_bus_failures = 0

    def _alerted(self) -> list[int]:
        """Servos whose last status packet had the alert bit (the driver records it on every reply)."""
        alerts = getattr(self.bus, "alerts", None)
        return [i for i in self.ids if i in alerts] if alerts else []

    def _servo_alert(self, ids: list[int], t: float) -> None:
        details = []
        for sid in ids:
            try:
                health = _health_dict(self.bus.read_health(sid))
                self.servo_health[sid] = health
                names = ", ".join(health.get("hardware_errors") or []) or "alert"
                details.append(f"{self._servo_name(sid)}: {names} (status 0x{int(health['hardware_error_status']):02X})")
            except BusError as exc:
                details.append(f"{self._servo_name(sid)}: alert (health unreadable: {exc})")
        self._latch("servo", "hardware error: " + "; ".join(details), t)

    def _bus_failure(self, exc: BusError, t: float) -> None:
        if isinstance(exc, ServoAlertError):
            self._latch("servo", f"{self._servo_name(exc.servo_id)}: hardware error ({exc})", t)
            return
        self.bus_errors += 1
        self.consecutive_bus_failures += 1
        self.last_bus_error = str(exc)
        if self.consecutive_bus_failures >= self.config.max_bus_failures and self.fault is None:
            self._latch("bus", f"{self.consecutive_bus_failures} consecutive bus failures; last: {exc}", t)

    def _read_health(self, t: float) -> None:
        sid = self.ids[self._health_index % len(self.ids)]
        self._health_index += 1
        try:
            health = self.bus.read_health(sid)
        except BusError as exc:
            if self.mode != "stop":
                self._bus_failure(exc, t)
            return
        record = _health_dict(health)
        self.servo_health[sid] = record
        volts = record.get("voltage_v")
        if isinstance(volts, (int, float)):
            reason = self.battery.update("servos", float(volts), t)
            if reason and self.fault is None:
                self._latch("battery", reason, t)
        if record.get("hardware_error") and self.fault is None:
            names = ", ".join(record.get("hardware_errors") or []) or "alert"
            self._latch("servo", f"hardware error: {self._servo_name(sid)}: {names} "
                        f"(status 0x{int(record['hardware_error_status']):02X})", t)

    def _check_power(self, t: float) -> None:
        sampler = self.sampler
        if sampler is None:
            return
        reading = sampler.latest_reading
        if reading is None or reading is self._last_power_reading:
            return
        self._last_power_reading = reading
        reason = self.battery.update("power sensor", reading.voltage_v, t)
        if reason and self.fault is None:
            self._latch("battery", reason, t)

    def _check_link_watchdog(self, t: float) -> None:
        limit = self.config.link_watchdog_s
        if limit <= 0 or self.mode != "walk" or self.fault is not None:
            return
        last = self._walk_since_s
        stats = self.link_stats
        if stats is not None and stats.last_valid_request_s is not None:
            last = max(last, stats.last_valid_request_s)
        if t - last > limit:
            self._latch("link_watchdog", f"no valid link request for {t - last:.2f} s (limit {limit:g} s)", t)

    def _after_stall(self, t: float) -> None:
        self.log(f"loop: resumed after a stall (watchdog trip {self.watchdog.trips})")
        if self.mode == "walk":
            try:
                self._enter("walk", t)
            except (BusError, Refusal) as exc:
                self._bus_failure(exc if isinstance(exc, BusError) else BusError(str(exc)), t)

    # ------------------------------------------------------------------ modes and faults (loop thread)

    def _enter(self, mode: str, t: float) -> None:
        if mode == "stop":
            self._stop_legs()
            self.mode = "stop"
            self.watchdog.arm(False)
            return
        if not self.torque_on:
            self.bus.set_torque(self.ids, True)
            self.torque_on = True
        if mode == "walk":
            readings = self.bus.read_positions(self.ids)
            if isinstance(readings, dict):
                readings = [readings.get(i) for i in self.ids]
            self.readings = list(readings)
            measured = [
                m.dead_zone_centre_leg_rad if r is None else servo_to_leg_angle(r, m.mirror_sign, m.zero_offset_rad)
                for r, m in zip(self.readings, self.mounts)]
            self.trajectory.start(t, measured)
            self._walk_since_s = t
        self.states = [LegState() for _ in self.ids]
        self.mode = mode
        self.watchdog.arm(True)

    def _configure(self) -> None:
        self.bus.configure_wheel_mode(self.ids, return_delay_s=self.config.return_delay_s)
        self.torque_on = False

    def _stop_legs(self) -> bool:
        """Zero speeds, then torque off; True if both reached the servos."""
        ok = True
        try:
            self.bus.write_speeds(dict.fromkeys(self.ids, 0.0))
        except BusError as exc:
            ok = False
            self.log(f"stop: zero speeds not written: {exc}")
        try:
            self.bus.set_torque(self.ids, False)
            self.torque_on = False
        except BusError as exc:
            ok = False
            self.log(f"stop: torque off not written: {exc}")
        return ok

    def _latch(self, kind: str, detail: str, t: float) -> None:
        fault = Fault(kind, detail, t - self.started_s)
        self.fault = fault
        self.fault_history = (self.fault_history + [fault])[-FAULT_HISTORY:]
        self.log(f"FAULT {kind}: {detail}; legs stopped")
        self._stop_legs()
        self.mode = "stop"
        self.watchdog.arm(False)

    def _clear_fault(self, t: float) -> None:
        """Clear the latched fault if its cause has gone; raises ``Refusal`` otherwise."""
        fault = self.fault
        if fault is None:
            return
        low = self.battery.low_now()
        if low:
            raise Refusal(messages.FAULT, f"cannot clear the {fault.kind} fault: {low}")
        self.watchdog.arm(False)
        try:
            if fault.kind in ("servo", "bus"):
                self._recover_servos()
        except BusError as exc:
            raise Refusal(messages.FAULT, f"cannot clear the {fault.kind} fault: {exc}") from exc
        self.log(f"fault cleared: {fault.kind}: {fault.detail}")
        self.fault = None
        self.consecutive_bus_failures = 0

    def _recover_servos(self) -> None:
        """Reboot servos reporting a hardware error, then wheel mode again; raises ``BusError``."""
        for sid in self.ids:
            health = _health_dict(self.bus.read_health(sid))
            self.servo_health[sid] = health
            if health.get("hardware_error"):
                self.bus.reboot(sid)
        self._configure()
        for sid in self.ids:
            health = _health_dict(self.bus.read_health(sid))
            self.servo_health[sid] = health
            if health.get("hardware_error"):
                raise BusError(f"{self._servo_name(sid)} still reports hardware error status "
                               f"0x{int(health['hardware_error_status']):02X} after a reboot")

    def safe_stop(self) -> bool:
        """Zero speeds and torque off, retried; True once the servos took both."""
        for _ in range(STOP_ATTEMPTS):
            if self._stop_legs():
                self.mode = "stop"
                return True
        self.mode = "stop"
        return False

    def _watchdog_stop(self) -> None:
        self.bus.write_speeds(dict.fromkeys(self.ids, 0.0))

    def _servo_name(self, sid: int | None) -> str:
        for leg in self.config.legs:
            if leg.servo_id == sid:
                return f"servo {sid} ({leg.name})"
        return f"servo {sid}"

    # ------------------------------------------------------------------ commands from the link (loop side)

    def _run_commands(self, t: float) -> None:
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return
            try:
                cmd.result = getattr(self, f"_cmd_{cmd.name}")(t, *cmd.args)
            except Refusal as exc:
                cmd.error = exc
            except (BusError, RobotError) as exc:
                cmd.error = Refusal(messages.FAULT, f"{cmd.name} failed on the servo bus: {exc}")
            except Exception as exc:  # noqa: BLE001 - a bad command must not stop the loop
                cmd.error = exc
            cmd.done.set()

    def _fail_pending_commands(self) -> None:
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return
            cmd.error = Refusal(messages.INTERNAL, "the runtime is shutting down")
            cmd.done.set()

    def _cmd_gait(self, t: float, design: Design) -> dict[str, Any]:
        self.design = design
        if self.mode == "walk":
            self.trajectory.request(design.gait, t)
            when = self.trajectory.boundary_time()
            return {"takes_effect": "at the next cycle boundary",
                    "switch_in_s": round(max(0.0, (when or t) - t), 4)}
        self.trajectory.set_gait_now(design.gait)
        return {"takes_effect": "when walking starts", "switch_in_s": None}

    def _cmd_mode(self, t: float, mode: str) -> dict[str, Any]:
        if mode != "stop":
            self._clear_fault(t)
            if self._trial_prev_mode is not None:
                self._trial_prev_mode = None  # an explicit mode overrides the trial's return
        if mode != self.mode or mode == "walk":
            self._enter(mode, t)
        return {"mode": self.mode}

    def _cmd_trial_start(self, t: float, walk: bool) -> dict[str, Any]:
        sampler = self.sampler
        if walk and self.fault is not None:
            raise Refusal(messages.FAULT, f"the legs are stopped by a {self.fault.kind} fault: {self.fault.detail}")
        if sampler.trial_running:
            sampler.stop_trial()
        if walk and self.mode != "walk":
            self._trial_prev_mode = self.mode
            self._enter("walk", t)
        else:
            self._trial_prev_mode = None
        sampler.start_trial()
        return {"trial": "started", "mode": self.mode}

    def _cmd_trial_stop(self, t: float) -> dict[str, Any]:
        sampler = self.sampler
        if not sampler.trial_running:
            raise Refusal(messages.NO_TRIAL, "no trial is running")
        summary = sampler.stop_trial()
        result = summary.to_dict()
        result["faults_during_trial"] = [f.to_dict() for f in self.fault_history
                                         if f.t_s >= (t - self.started_s) - summary.duration_s]
        previous, self._trial_prev_mode = self._trial_prev_mode, None
        if previous is not None and self.fault is None and previous != self.mode:
            self._enter(previous, t)
        result["mode"] = self.mode
        return result

    # ------------------------------------------------------------------ the link handler (link thread)

    def handle(self, request: Request) -> dict[str, Any]:
        kind = request.type
        if kind == "ping":
            return {"robot": self.config.name, "mode": self.mode, "uptime_s": round(self.clock() - self.started_s, 3)}
        if kind == "status":
            return self.status()
        if kind == "push":
            return self._push(request.body["design"], bool(request.body.get("force", False)))
        if kind == "mode":
            return self._post("mode", request.body["mode"], timeout_s=RECOVERY_TIMEOUT_S)
        if kind == "trial_start":
            self._require_sampler()
            return self._post("trial_start", bool(request.body.get("walk", True)))
        if kind == "trial_stop":
            self._require_sampler()
            return self._post("trial_stop")
        raise Refusal(messages.UNKNOWN_TYPE, f"request type {kind!r}")

    def _require_sampler(self) -> None:
        if self.sampler is None:
            raise Refusal(messages.NO_POWER_SENSOR, "this runtime has no power sensor (start it with --power SPEC)")

    def _push(self, obj: Any, force: bool) -> dict[str, Any]:
        design = accept_design(obj, self.config.whegs, self.config.wheg_tolerance_mm, force)
        if self.store is not None:
            try:
                self.store.save_design(design)
            except (OSError, RobotError) as exc:
                raise Refusal(messages.INTERNAL, f"the design could not be stored, so it was not applied: {exc}") \
                    from exc
        result = self._post("gait", design)
        result.update({"accepted": True, "stored": self.store is not None, "design": design.to_dict(),
                       "running_gait": self.trajectory.gait.to_dict(), "mode": self.mode})
        if force and design.morphology is not None:
            result["forced"] = True
        return result

    def _post(self, name: str, *args: Any, timeout_s: float = COMMAND_TIMEOUT_S) -> dict[str, Any]:
        if self._shutdown.is_set():
            raise Refusal(messages.INTERNAL, "the runtime is shutting down")
        cmd = _Command(name, args)
        self._commands.put(cmd)
        if not cmd.done.wait(timeout_s):
            raise Refusal(messages.INTERNAL, f"the control loop did not take the {name} request within "
                          f"{timeout_s:g} s")
        if cmd.error is not None:
            raise cmd.error
        return cmd.result

    # ------------------------------------------------------------------ status (any thread)

    def loop_stats(self) -> dict[str, Any]:
        timer = self.timer
        jitter = timer.jitter_s()
        n = min(self._work_n, WORK_WINDOW)
        work = self._work_s[:n] if self._work_n <= WORK_WINDOW else list(self._work_s)
        cpu = self._cpu_s[:n] if self._work_n <= WORK_WINDOW else list(self._cpu_s)
        return {
            "rate_hz": self.config.rate_hz,
            "rate_reached_hz": round(timer.rate_reached_hz(), 2),
            "ticks": timer.ticks,
            "overruns": timer.overruns,
            "skipped_ticks": timer.skipped,
            "jitter_p50_ms": round(percentile(jitter, 0.5) * 1e3, 3),
            "jitter_p99_ms": round(percentile(jitter, 0.99) * 1e3, 3),
            "tick_work_p50_ms": round(percentile(work, 0.5) * 1e3, 3),
            "tick_work_p99_ms": round(percentile(work, 0.99) * 1e3, 3),
            "cpu_per_tick_ms": round((sum(cpu) / len(cpu)) * 1e3, 4) if cpu else 0.0,
            "watchdog_trips": self.watchdog.trips,
            "bus_errors": self.bus_errors,
            "last_bus_error": self.last_bus_error,
            "gait_switches": len(self.trajectory.switches),
        }

    def status(self) -> dict[str, Any]:
        now = self.clock()
        traj = self.trajectory
        pending = traj.pending
        switch_at = traj.boundary_time()
        legs = []
        for leg, mount, reading in zip(self.config.legs, self.mounts, list(self.readings)):
            angle = None if reading is None else servo_to_leg_angle(reading, mount.mirror_sign, mount.zero_offset_rad)
            legs.append({"leg": leg.number, "name": leg.name, "servo_id": leg.servo_id,
                         "angle_deg": None if angle is None else round(math.degrees(angle), 2)})
        out: dict[str, Any] = {
            "robot": self.config.name,
            "uptime_s": round(now - self.started_s, 3),
            # The runtime's clock (time.monotonic: comparable across processes on this computer).
            "clock_s": now,
            "mode": self.mode,
            "torque_on": self.torque_on,
            "gait": traj.gait.to_dict(),
            "pending_gait": pending.to_dict() if pending is not None else None,
            "switch_in_s": round(switch_at - now, 4) if switch_at is not None else None,
            "phase": traj.phase(now) if self.mode == "walk" else None,
            "last_switch": ({"clock_s": traj.switches[-1].t_s, "phase": traj.switches[-1].phase,
                             "gait": traj.switches[-1].gait.to_dict()} if traj.switches else None),
            "design": self.design.to_dict(),
            "installed_whegs": self.config.whegs.to_dict(),
            "loop": self.loop_stats(),
            "fault": self.fault.to_dict() if self.fault is not None else None,
            "faults": [f.to_dict() for f in self.fault_history],
            "battery": self.battery.to_dict(),
            "energy": self._energy_status(),
            "servos": {str(k): v for k, v in sorted(self.servo_health.items())},
            "legs": legs,
            "link": self.link_stats.to_dict() if self.link_stats is not None else None,
            "warnings": list(self.warnings),
        }
        return out

    def _energy_status(self) -> dict[str, Any] | None:
        sampler = self.sampler
        if sampler is None:
            return None
        totals = sampler.totals()
        out = {"energy_j": round(totals.energy_j, 6), "duration_s": round(totals.duration_s, 3),
               "mean_power_w": round(totals.mean_power_w, 6), "rate_hz": round(totals.rate_hz, 1),
               "missed": totals.missed, "lost_samples": totals.lost_samples,
               "trial_running": sampler.trial_running}
        failure = getattr(sampler, "failure", None)
        if failure is not None:
            out["sampler_failure"] = f"{type(failure).__name__}: {failure}"
        latest = sampler.latest_reading
        if latest is not None:
            out.update(voltage_v=round(latest.voltage_v, 4), current_a=round(latest.current_a, 4),
                       power_w=round(latest.power_w, 4))
        return out


def _health_dict(health: Any) -> dict[str, Any]:
    """A driver health record as plain JSON values (the driver's dataclass or a mapping)."""
    if isinstance(health, dict):
        items = dict(health)
    elif hasattr(health, "_asdict"):
        items = dict(health._asdict())
    elif hasattr(health, "__dataclass_fields__"):
        items = {k: getattr(health, k) for k in health.__dataclass_fields__}
    else:
        items = {k: v for k, v in vars(health).items() if not k.startswith("_")}
    out: dict[str, Any] = {}
    for key, value in items.items():
        if isinstance(value, float):
            out[key] = round(value, 4) if math.isfinite(value) else None
        elif isinstance(value, (bool, int, str)) or value is None:
            out[key] = value
        elif isinstance(value, (list, tuple, frozenset, set)):
            out[key] = [str(v) for v in value]
        else:
            out[key] = str(value)
    names = getattr(health, "hardware_errors", None)
    if names is not None and "hardware_errors" not in out:
        out["hardware_errors"] = [str(n) for n in names]
    if "hardware_error" not in out:
        status = out.get("hardware_error_status", 0) or 0
        out["hardware_error"] = bool(status) or bool(out.get("alert"))
    out.setdefault("hardware_error_status", 0)
    return out
