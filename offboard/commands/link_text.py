"""What the link commands print for people: the robot's status as a short summary, a trial's
figures, the whegs-changed hint. Pure (``--json`` prints the objects themselves)."""

from __future__ import annotations

import datetime
from typing import Any

_WHEG_KEYS = (("front", "front_wheg_length_mm"), ("back", "back_wheg_length_mm"), ("thickness", "wheg_thickness_mm"))


def _num(value: Any, fmt: str = "g", unit: str = "") -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return "?"
    return f"{value:{fmt}}{' ' + unit if unit else ''}"


def whegs_text(whegs: Any) -> str:
    """``front 58 mm, back 58 mm, thickness 1.7 mm``."""
    if not isinstance(whegs, dict):
        return "unknown"
    return ", ".join(f"{label} {_num(whegs.get(key), 'g', 'mm')}" for label, key in _WHEG_KEYS)


def gait_text(gait: Any) -> str:
    if not isinstance(gait, dict):
        return "unknown"
    return (f"period {_num(gait.get('period_s'), 'g', 's')}, duty {_num(gait.get('duty_factor'))}, "
            f"slow arc {_num(gait.get('slow_start_deg'))}..{_num(gait.get('slow_end_deg'))} deg")


def whegs_origin_text(origin: Any) -> str:
    if not isinstance(origin, dict):
        return ""
    source = origin.get("source") or "?"
    if origin.get("from") == "confirmed":
        when = origin.get("confirmed_at_unix")
        stamp = ""
        if isinstance(when, (int, float)) and not isinstance(when, bool) and 0 < when < 1e11:
            stamp = " on " + datetime.datetime.fromtimestamp(when).strftime("%Y-%m-%d %H:%M")
        return f"confirmed{stamp} from {source}"
    return f"from {source}"


def status_summary(status: dict[str, Any]) -> str:
    """The robot's status in a few lines: who, mode, gait, whegs, faults, battery, energy, loop, link."""
    lines = []
    link = status.get("link") if isinstance(status.get("link"), dict) else {}
    auth = link.get("auth") or status.get("link_auth") or "?"
    lines.append(f"robot     {status.get('robot', '?')} (rhex-codesign {status.get('version', '?')}), "
                 f"up {_num(status.get('uptime_s'), '.1f', 's')}, link auth {auth}")
    torque = " (torque on)" if status.get("torque_on") else " (torque off)"
    lines.append(f"mode      {status.get('mode', '?')}{torque}")
    gait = f"gait      {gait_text(status.get('gait'))}"
    if isinstance(status.get("pending_gait"), dict):
        gait += f"; next: {gait_text(status['pending_gait'])} in {_num(status.get('switch_in_s'), '.2f', 's')}"
    lines.append(gait)
    origin = whegs_origin_text(status.get("whegs_source"))
    lines.append(f"whegs     {whegs_text(status.get('installed_whegs'))}{' (' + origin + ')' if origin else ''}")
    fault = status.get("fault")
    faults = status.get("faults") if isinstance(status.get("faults"), list) else []
    if isinstance(fault, dict):
        text = f"fault     {fault.get('kind', '?')}: {fault.get('detail', '')} (clear with: mode walk or mode stand)"
    else:
        text = "fault     none"
    if faults:
        text += f"; {len(faults)} since start"
    lines.append(text)
    battery = status.get("battery") if isinstance(status.get("battery"), dict) else {}
    volts = battery.get("voltage_v")
    lines.append(f"battery   {_num(volts, '.2f', 'V') if volts is not None else 'no reading yet'} "
                 f"(stops under {_num(battery.get('min_voltage_v'), 'g', 'V')})")
    energy = status.get("energy")
    if isinstance(energy, dict):
        now = f", {_num(energy['power_w'], '.2f', 'W')} now" if "power_w" in energy else ""
        trial = ", trial running" if energy.get("trial_running") else ""
        lines.append(f"energy    {_num(energy.get('energy_j'), '.2f', 'J')} over {_num(energy.get('duration_s'), '.1f', 's')}"
                     f"{now}{trial}")
    else:
        lines.append("energy    no power sensor")
    loop = status.get("loop") if isinstance(status.get("loop"), dict) else {}
    lines.append(f"loop      {_num(loop.get('rate_reached_hz'), '.1f')} of {_num(loop.get('rate_hz'), 'g', 'Hz')}, "
                 f"{_num(loop.get('overruns'))} overruns, jitter p99 {_num(loop.get('jitter_p99_ms'), 'g', 'ms')}, "
                 f"{_num(loop.get('bus_errors'))} bus errors")
    for warning in status.get("warnings") or []:
        lines.append(f"warning   {warning}")
    return "\n".join(lines)


def trial_text(result: dict[str, Any]) -> str:
    """A trial's figures, one per line (``energy_j: 12.3``): the JSON keys, for grep and eyes alike."""
    lines = []
    for key in ("trial_id", "energy_j", "duration_s", "mean_power_w", "distance_m", "speed_m_per_s", "efficiency_m_per_j",
                "samples", "missed_samples", "lost_s", "mode"):
        if key in result:
            value = result[key]
            lines.append(f"{key}: {value:.6g}" if isinstance(value, float) else f"{key}: {value}")
    faults = result.get("faults_during_trial")
    if faults:
        lines.append(f"faults_during_trial: {len(faults)} (the figures include a stop)")
    return "\n".join(lines)


def whegs_changed_hint(detail: str, design: str, link_args: str) -> str:
    """The refusal of a push for other whegs, and the one command that records new ones as fitted."""
    return (f"the robot refused: {detail}. Once the new whegs are fitted, confirm them with: "
            f"rhex-codesign whegs {design} {link_args}, then push again (or push --force to walk this gait on the "
            f"whegs now fitted)")
