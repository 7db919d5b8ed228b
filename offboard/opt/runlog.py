"""``trials.jsonl``: one JSON line per finished trial, appended, flushed and fsynced as it finishes.

Each line is written with a single ``write`` on an ``O_APPEND`` descriptor, then ``fsync``ed, so a
run killed with SIGKILL (or a power cut) leaves every finished trial on disk and at worst a torn
last line without its newline. Reading ignores that torn tail; reopening the log to resume moves
the torn bytes aside to ``trials.jsonl.torn`` and truncates them off, so the next line starts
clean. Any other unreadable line is an error naming its line number: the log is never rewritten.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared import json_limits
from shared.durable import AppendLog, Lines, read_lines

from .errors import RunLogError

STATUS_OK = "ok"
STATUS_FAILED = "failed"


def finite_number(value: Any) -> float | None:
    """A finite float, or None for anything else (missing, NaN, infinite, a flag, a string)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def json_safe(value: Any) -> Any:
    """Plain JSON types (metrics from any evaluator); numpy scalars become Python numbers and non-finite floats become None."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalar / 0-d array
        try:
            return json_safe(value.item())
        except (TypeError, ValueError):
            pass
    if hasattr(value, "tolist"):
        return json_safe(value.tolist())
    return str(value)


@dataclass(frozen=True)
class TrialRecord:
    """One finished trial. ``x`` is the unit-cube point; ``objective`` is None for a failure."""

    index: int
    status: str
    x: tuple[float, ...]
    design: Mapping[str, Any]
    metrics: Mapping[str, Any] | None
    objective: tuple[float, ...] | None
    error: str | None
    seed: int
    terrain: str
    wall_s: float
    cpu_s: float
    worker: str
    proposal: Mapping[str, Any] = field(default_factory=dict)
    finished_unix: float = 0.0
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def fell(self) -> bool:
        return bool(self.metrics and self.metrics.get("fell"))

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "status": self.status,
            "x": list(self.x),
            "design": json_safe(self.design),
            "metrics": json_safe(self.metrics) if self.metrics is not None else None,
            "objective": list(self.objective) if self.objective is not None else None,
            "error": self.error,
            "seed": self.seed,
            "terrain": self.terrain,
            "wall_s": self.wall_s,
            "cpu_s": self.cpu_s,
            "worker": self.worker,
            "proposal": json_safe(self.proposal),
            "finished_unix": self.finished_unix,
            "traceback": self.traceback,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), allow_nan=False, separators=(",", ":"))

    @classmethod
    def from_dict(cls, obj: Any) -> TrialRecord:
        """Build a record from a decoded line; raises ``ValueError`` saying what is wrong."""
        if not isinstance(obj, Mapping):
            raise ValueError("a trial record must be a JSON object")
        try:
            index = obj["index"]
            status = obj["status"]
            x = obj["x"]
        except KeyError as exc:
            raise ValueError(f"missing field {exc.args[0]!r}") from None
        if not isinstance(index, int) or isinstance(index, bool) or index < 0:
            raise ValueError(f"index must be a whole number >= 0 (got {index!r})")
        if status not in (STATUS_OK, STATUS_FAILED):
            raise ValueError(f"status must be 'ok' or 'failed' (got {status!r})")
        if not isinstance(x, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
            raise ValueError("x must be a list of numbers")
        objective = obj.get("objective")
        if status == STATUS_OK:
            if not isinstance(objective, list) or not objective or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in objective):
                raise ValueError("an ok trial needs its objective values")
            objective = tuple(float(v) for v in objective)
        else:
            objective = None
        return cls(
            index=index, status=status, x=tuple(float(v) for v in x),
            design=dict(obj.get("design") or {}),
            metrics=obj.get("metrics"),
            objective=objective,
            error=obj.get("error"),
            seed=int(obj.get("seed", 0)),
            terrain=str(obj.get("terrain", "")),
            wall_s=float(obj.get("wall_s", 0.0)),
            cpu_s=float(obj.get("cpu_s", 0.0)),
            worker=str(obj.get("worker", "")),
            proposal=dict(obj.get("proposal") or {}),
            finished_unix=float(obj.get("finished_unix", 0.0)),
            traceback=obj.get("traceback"),
        )


@dataclass(frozen=True)
class LogContents:
    records: tuple[TrialRecord, ...]
    lines: Lines             # the file's complete lines and its torn tail, as read

    @property
    def good_bytes(self) -> int:
        """Length of the file up to and including the last complete line."""
        return self.lines.good_bytes

    @property
    def torn_tail(self) -> bytes:
        """Bytes after the last newline (a line cut by a kill), usually empty."""
        return self.lines.torn_tail


def read_log(path: str | Path) -> LogContents:
    """Read every complete line; the bytes after the last newline are reported, not parsed."""
    path = Path(path)
    lines = read_lines(path)
    records: list[TrialRecord] = []
    seen: set[int] = set()
    for number, raw in lines.numbered:
        try:
            record = TrialRecord.from_dict(json_limits.loads(raw))
        except (ValueError, UnicodeDecodeError) as exc:
            raise RunLogError(f"{path}:{number}: not a trial record: {exc}") from exc
        if record.index in seen:
            raise RunLogError(f"{path}:{number}: trial {record.index} appears twice")
        seen.add(record.index)
        records.append(record)
    return LogContents(tuple(records), lines)


class RunLog:
    """The append-only trial log of one run folder.

    ``RunLog(path)`` reads what is there (raising ``RunLogError`` on corruption), sets a torn tail
    aside, and opens the file for appending; ``records`` lists the trials in the order they finished.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        contents = read_log(self.path)
        self._file = AppendLog(self.path, contents.lines)
        self.records: list[TrialRecord] = list(contents.records)
        self._indices = {r.index for r in self.records}
        self.torn_bytes = self._file.torn_bytes

    @property
    def indices(self) -> frozenset[int]:
        return frozenset(self._indices)

    def append(self, record: TrialRecord) -> None:
        if self._file.closed:
            raise RunLogError(f"{self.path}: log is closed")
        if record.index in self._indices:
            raise RunLogError(f"{self.path}: trial {record.index} is already logged")
        self._file.append(record.to_json())
        self.records.append(record)
        self._indices.add(record.index)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
