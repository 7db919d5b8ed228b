"""Rewriting the ``[legs]`` table of a robot config (TOML) and keeping everything else as it was. Pure.

``rhex-robot zero`` measures each leg's zero offset and must store it without disturbing the rest
of a file people edit by hand (comments, order, other tables). The standard library reads TOML but
does not write it, and the ``[legs]`` table has one shape: one line per leg. So the rewrite works
on lines: inside ``[legs]`` the key lines are replaced by six new ones where the first stood
(comments and blank lines stay), ``[legs.NAME]`` sub-tables are folded into them, and a file
without ``[legs]`` gets the table appended. The result is then parsed again and must hold the new
offsets and every other setting unchanged (``LegsRewriteError`` otherwise: nothing is written).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace

from firmware_py.config import LegConfig, RobotConfig, parse_config
from firmware_py.errors import ConfigError

_HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-\"' ]+?)\s*\]\s*(#.*)?$")
_ARRAY_HEADER = re.compile(r"^\s*\[\[")


class LegsRewriteError(ConfigError):
    """The ``[legs]`` table could not be rewritten safely; the file is left as it was."""


@dataclass(frozen=True)
class LegEntry:
    name: str
    servo_id: int
    zero_offset_deg: float


def leg_line(entry: LegEntry) -> str:
    return f"{entry.name:<12} = {{ servo_id = {entry.servo_id}, zero_offset_deg = {entry.zero_offset_deg:.1f} }}\n"


def _table_of(line: str) -> str | None:
    """The table a header line opens (``legs``, ``legs.front_left``), or None for other lines."""
    if _ARRAY_HEADER.match(line):
        return "[["
    m = _HEADER.match(line)
    if not m:
        return None
    return ".".join(part.strip().strip("\"'") for part in m.group(1).split("."))


def _is_key_line(line: str) -> bool:
    stripped = line.strip()
    return bool(stripped) and not stripped.startswith("#")


def rewrite_legs(text: str, entries: Sequence[LegEntry]) -> str:
    """``text`` with its ``[legs]`` table holding ``entries`` (see the module docstring): each leg's
    line is replaced where it stands, legs the table lacked follow its last leg line."""
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines[-1] += "\n"
    by_name = {e.name: leg_line(e) for e in entries}
    out: list[str] = []
    table: str | None = ""  # the root table
    legs_at: int | None = None  # where lines of legs not yet written go (after the last one written)
    written: set[str] = set()

    def open_legs() -> None:
        nonlocal legs_at
        if legs_at is None:
            out.append("[legs]\n")
            legs_at = len(out)

    for line in lines:
        opened = _table_of(line)
        if opened is not None:
            table = opened
            if table == "legs":
                out.append(line)
                if legs_at is None:
                    legs_at = len(out)
            elif table.startswith("legs."):
                open_legs()  # a [legs.NAME] sub-table: folded into [legs]
            else:
                out.append(line)
            continue
        in_legs = table == "legs" or (table or "").startswith("legs.")
        if in_legs:
            if not _is_key_line(line):
                if table == "legs":
                    out.append(line)
                continue
            name = _key_of(line)
            if table == "legs" and name in by_name and name not in written:
                out.append(by_name[name])
                written.add(name)
                legs_at = len(out)
            elif table != "legs":
                sub = table.split(".", 1)[1]
                if sub in by_name and sub not in written:
                    out.insert(legs_at, by_name[sub])
                    written.add(sub)
                    legs_at += 1
            else:
                out.append(line)  # not a leg: left for the check to refuse
            continue
        if table == "" and _key_of(line) == "legs":
            raise LegsRewriteError("the config sets legs with dotted keys outside a [legs] table; "
                                   "move them into [legs] so that zero can rewrite them")
        out.append(line)
    if legs_at is None:
        if out and out[-1].strip():
            out.append("\n")
        open_legs()
    missing = [by_name[e.name] for e in entries if e.name not in written]
    out[legs_at:legs_at] = missing
    return "".join(out)


def _key_of(line: str) -> str | None:
    """The first key of a ``key = value`` line (``front_left``; ``legs`` for ``legs.front_left.x``)."""
    m = re.match(r"^\s*[\"']?([A-Za-z0-9_\-]+)[\"']?\s*[.=]", line)
    return m.group(1) if m and _is_key_line(line) else None


def with_zero_offsets(text: str, offsets_deg: Sequence[float], source: str | None = None) -> str:
    """``text`` with each leg's zero offset replaced (leg order of ``shared.legs``), everything else kept.

    ``ConfigError`` if ``text`` is not a valid config; ``LegsRewriteError`` if the rewritten file would
    not read back as the same config with the new offsets.
    """
    before = parse_config(text, source)
    if len(offsets_deg) != len(before.legs):
        raise ValueError(f"{len(offsets_deg)} offsets for {len(before.legs)} legs")
    entries = [LegEntry(leg.name, leg.servo_id, round(deg % 360.0, 1) % 360.0)
               for leg, deg in zip(before.legs, offsets_deg)]
    new_text = rewrite_legs(text, entries)
    try:
        after = parse_config(new_text, source)
    except ConfigError as exc:
        raise LegsRewriteError(f"the rewritten config does not read back ({exc}); nothing was written") from exc
    _check_same_but_offsets(before, after, entries)
    return new_text


def _check_same_but_offsets(before: RobotConfig, after: RobotConfig, entries: Sequence[LegEntry]) -> None:
    expected = tuple(LegConfig(leg.number, leg.name, e.servo_id, math.radians(e.zero_offset_deg) % (2 * math.pi),
                               leg.mirror_sign) for leg, e in zip(before.legs, entries))
    if replace(after, legs=before.legs) != before:
        raise LegsRewriteError("rewriting [legs] would change other settings of the config (a multi-line value "
                               "inside [legs]?); nothing was written: edit [legs] by hand")
    if any(abs(a.zero_offset_rad - b.zero_offset_rad) > 1e-9 or a.servo_id != b.servo_id
           for a, b in zip(after.legs, expected)):
        raise LegsRewriteError("the rewritten [legs] table does not read back with the measured offsets; "
                               "nothing was written: edit [legs] by hand")
