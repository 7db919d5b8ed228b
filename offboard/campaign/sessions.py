"""``sessions.jsonl``: one line when a campaign session starts and one when it ends, and their totals.

A session killed with SIGKILL writes no end line; its wall time is then not counted, and the
totals say how many sessions were interrupted.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.opt.runlog import json_safe
from shared import json_limits
from shared.durable import AppendLog, read_lines

SESSIONS_FILE = "sessions.jsonl"


def log_session(out: Path, entry: Mapping[str, Any]) -> None:
    """Append one session line (fsynced)."""
    with AppendLog(out / SESSIONS_FILE) as log:
        log.append(json.dumps(json_safe(entry), separators=(",", ":")))


def read_sessions(out: Path) -> list[dict[str, Any]]:
    """The session lines (a torn last one ignored)."""
    lines = []
    for _, raw in read_lines(out / SESSIONS_FILE).numbered:
        try:
            obj = json_limits.loads(raw)
        except ValueError:
            continue
        if isinstance(obj, dict):
            lines.append(obj)
    return lines


@dataclass(frozen=True)
class SessionTotals:
    """What ``sessions.jsonl`` says of the campaign's sessions: how many started and ended, and
    the wall time of those that ended (a killed session writes no end line)."""

    started: int
    ended: int
    wall_s: float

    @property
    def interrupted(self) -> int:
        return self.started - self.ended


def session_totals(out: Path) -> SessionTotals:
    sessions = read_sessions(out)
    ended = [s for s in sessions if s.get("event") == "end"]
    return SessionTotals(sum(1 for s in sessions if s.get("event") == "start"), len(ended),
                         sum(float(s.get("wall_s", 0.0)) for s in ended))
