"""A DC-motor model of the XL-320 in wheel mode, from its datasheet, shared by every simulator.

In wheel mode the moving-speed value is an output ratio u in [-1, 1] (effectively a PWM duty), not
a closed-loop speed. The motor then behaves as a DC motor driven at u * V: output torque falls
linearly from u * stall torque at zero speed to zero at u * no-load speed, and both scale with the
supply voltage. Current follows torque (I = tau / K_t), the winding resistance comes from the stall
current (R = V_rated / I_stall), and the supply power of one servo is I * (I R + K_e omega), never
negative: the XL-320's driver does not return energy to the battery.

All quantities are at the output shaft (after the 238:1 gearbox), in SI units. The simulated servo
bus (``hil``) and the MuJoCo model (``offboard``) use these functions, so both spend the same
energy for the same motion.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

RPM = 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class MotorSpec:
    """XL-320 datasheet values at the rated voltage, plus the friction and idle draw we assume."""

    rated_voltage_v: float = 7.4
    stall_torque_nm: float = 0.39
    no_load_speed_rad_s: float = 114.0 * RPM
    stall_current_a: float = 1.1
    gear_ratio: float = 238.0
    # Gear friction at the output, not in the datasheet: a Coulomb part and a viscous part chosen
    # so that the no-load speed loses a few percent (the datasheet's no-load figure includes it).
    coulomb_friction_nm: float = 0.01
    viscous_friction_nm_s: float = 0.0005
    # Reflected rotor inertia at the output (rotor about 1e-8 kg m^2 times 238^2), an estimate.
    output_inertia_kg_m2: float = 6e-4
    # Quiescent draw of one servo's electronics (MCU, driver, LED off); an assumption, not measured.
    idle_current_a: float = 0.01

    @property
    def winding_resistance_ohm(self) -> float:
        return self.rated_voltage_v / self.stall_current_a

    @property
    def torque_constant_nm_per_a(self) -> float:
        return self.stall_torque_nm / self.stall_current_a

    @property
    def back_emf_v_s_per_rad(self) -> float:
        return self.rated_voltage_v / self.no_load_speed_rad_s

    @property
    def damping_nm_s_per_rad(self) -> float:
        """Slope of the torque-speed line (stall torque over no-load speed), voltage independent."""
        return self.stall_torque_nm / self.no_load_speed_rad_s

    @functools.cached_property
    def group_constants(self) -> tuple[float, float, float, float, float, float]:
        """(stall torque per volt, damping, K_t, R, K_e, idle current): what ``servo_group_powers``
        needs, worked out once per spec (hashing the spec for a cache cost as much as the sums)."""
        return (self.stall_torque_nm / self.rated_voltage_v, self.damping_nm_s_per_rad, self.torque_constant_nm_per_a,
                self.winding_resistance_ohm, self.back_emf_v_s_per_rad, self.idle_current_a)


XL320 = MotorSpec()


def clamp_ratio(command_ratio: float) -> float:
    if command_ratio != command_ratio:  # NaN never drives a motor
        return 0.0
    return -1.0 if command_ratio < -1.0 else 1.0 if command_ratio > 1.0 else command_ratio


def drive_torque(command_ratio: float, speed_rad_s: float, supply_v: float, spec: MotorSpec = XL320) -> float:
    """Electromagnetic torque at the output (N m) before gear friction.

    tau = u * tau_stall(V) - (tau_stall / omega_no_load) * omega, with tau_stall(V) proportional to V.
    """
    u = clamp_ratio(command_ratio)
    return spec.stall_torque_nm * (u * supply_v / spec.rated_voltage_v) - spec.damping_nm_s_per_rad * speed_rad_s


def friction_torque(speed_rad_s: float, spec: MotorSpec = XL320) -> float:
    """Gear friction opposing motion (N m, sign opposite to speed; 0 at rest)."""
    if speed_rad_s == 0.0:
        return 0.0
    return -math.copysign(spec.coulomb_friction_nm, speed_rad_s) - spec.viscous_friction_nm_s * speed_rad_s


def winding_current(drive_torque_nm: float, spec: MotorSpec = XL320) -> float:
    """Signed winding current (A) that produces ``drive_torque_nm``."""
    return drive_torque_nm / spec.torque_constant_nm_per_a


def supply_power(drive_torque_nm: float, speed_rad_s: float, spec: MotorSpec = XL320) -> float:
    """Electrical power one servo draws from the supply (W), never negative, idle draw excluded."""
    current = winding_current(drive_torque_nm, spec)
    power = current * (current * spec.winding_resistance_ohm + spec.back_emf_v_s_per_rad * speed_rad_s)
    return power if power > 0.0 else 0.0


def idle_power(supply_v: float, spec: MotorSpec = XL320) -> float:
    return spec.idle_current_a * supply_v


def supply_current(drive_torque_nm: float, speed_rad_s: float, supply_v: float, spec: MotorSpec = XL320) -> float:
    """Current one servo draws from the supply (A), idle draw included."""
    return (supply_power(drive_torque_nm, speed_rad_s, spec) + idle_power(supply_v, spec)) / supply_v


def servo_group_powers(command_ratios: list[float], speeds_rad_s: list[float], supply_v: float,
                       torque_enabled: list[bool] | None = None,
                       spec: MotorSpec = XL320) -> tuple[float, float, float]:
    """Summed over a group of servos: (supply W with idle draw, mechanical W, signed W).

    The same model as ``drive_torque`` + ``supply_power`` + ``idle_power`` per servo, in one call
    for a simulator's hot loop; mechanical sums max(0, tau * omega) per servo, signed sums tau *
    omega. A servo with torque disabled drives nothing (and draws only its idle current).
    """
    stall_per_volt, slope, kt, r, ke, idle_a = spec.group_constants
    gain = stall_per_volt * supply_v
    electrical = len(command_ratios) * idle_a * supply_v
    mechanical = signed = 0.0
    if torque_enabled is not None and not all(torque_enabled):
        command_ratios = [u if on else 0.0 for u, on in zip(command_ratios, torque_enabled)]
        slopes = [slope if on else 0.0 for on in torque_enabled]
    else:
        slopes = (slope,) * len(command_ratios)
    for u, w, slope in zip(command_ratios, speeds_rad_s, slopes):
        u = 0.0 if u != u else -1.0 if u < -1.0 else 1.0 if u > 1.0 else u  # clamp_ratio, inlined
        tau = gain * u - slope * w
        current = tau / kt
        p_el = current * (current * r + ke * w)
        if p_el > 0.0:
            electrical += p_el
        p = tau * w
        signed += p
        if p > 0.0:
            mechanical += p
    return electrical, mechanical, signed
