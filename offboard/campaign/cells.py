"""``crosseval.jsonl``: one JSON line per finished cross-evaluation cell (a design, a terrain, a seed).

Written as ``trials.jsonl`` is: one ``write`` per line on an ``O_APPEND`` descriptor, then
``fsync``, so a campaign killed with SIGKILL keeps every finished cell and at worst leaves a torn
last line. Reading ignores that tail; reopening moves it aside to ``crosseval.jsonl.torn``. Any
other unreadable line is an error naming its line number.

A cell is found again by its ``key``: the design's parameters (not its name or meta), the terrain,
the seed and the trial settings, so a resumed campaign reuses exactly the cells it would rerun.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.opt.runlog import finite_number, json_safe
from shared import json_limits
from shared.durable import AppendLog, Lines, read_lines
from shared.schema import Design

from .errors import CellLogError

CELL_LOG = "crosseval.jsonl"


def cell_key(design: Design, terrain: str, seed: int, duration_s: float, power_model: str, evaluator: str) -> str:
    """A short stable id of what a cell computes (the design's parameters and the trial settings)."""
    body = {"gait": design.to_dict()["gait"], "morphology": design.to_dict().get("morphology"),
            "terrain": terrain, "seed": int(seed), "duration_s": float(duration_s),
            "power_model": power_model, "evaluator": evaluator}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


@dataclass(frozen=True)
class CellRecord:
    """One finished cell. ``metrics`` is None when the trial raised (``error`` says why)."""

    key: str
    design_name: str
    design: Mapping[str, Any]
    terrain: str
    seed: int
    metrics: Mapping[str, Any] | None
    error: str | None
    wall_s: float = 0.0
    cpu_s: float = 0.0
    worker: str = ""
    finished_unix: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None and self.metrics is not None

    def metric(self, name: str) -> float | None:
        """A finite number from the metrics, else None."""
        return finite_number(self.metrics.get(name)) if self.ok else None

    @property
    def fell(self) -> bool:
        return bool(self.metrics and self.metrics.get("fell"))

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "design_name": self.design_name, "design": json_safe(self.design),
                "terrain": self.terrain, "seed": self.seed,
                "metrics": json_safe(self.metrics) if self.metrics is not None else None,
                "error": self.error, "wall_s": self.wall_s, "cpu_s": self.cpu_s, "worker": self.worker,
                "finished_unix": self.finished_unix}

    @classmethod
    def from_dict(cls, obj: Any) -> CellRecord:
        if not isinstance(obj, Mapping):
            raise ValueError("a cell record must be a JSON object")
        for name, kind in (("key", str), ("design_name", str), ("terrain", str), ("seed", int)):
            if name not in obj:
                raise ValueError(f"missing field {name!r}")
            if not isinstance(obj[name], kind) or isinstance(obj[name], bool):
                raise ValueError(f"{name} must be a {kind.__name__} (got {obj[name]!r})")
        metrics = obj.get("metrics")
        if metrics is not None and not isinstance(metrics, Mapping):
            raise ValueError("metrics must be an object or null")
        error = obj.get("error")
        if metrics is None and error is None:
            raise ValueError("a cell without metrics must say its error")
        return cls(key=obj["key"], design_name=obj["design_name"], design=dict(obj.get("design") or {}),
                   terrain=obj["terrain"], seed=obj["seed"], metrics=metrics,
                   error=None if error is None else str(error), wall_s=float(obj.get("wall_s", 0.0)),
                   cpu_s=float(obj.get("cpu_s", 0.0)), worker=str(obj.get("worker", "")),
                   finished_unix=float(obj.get("finished_unix", 0.0)))


def read_cells(path: str | Path) -> tuple[list[CellRecord], int, bytes]:
    """(records of the complete lines, bytes up to the last newline, the torn tail after it)."""
    records, lines = _parse(Path(path))
    return records, lines.good_bytes, lines.torn_tail


def _parse(path: Path) -> tuple[list[CellRecord], Lines]:
    lines = read_lines(path)
    records = []
    for number, raw in lines.numbered:
        try:
            records.append(CellRecord.from_dict(json_limits.loads(raw)))
        except (ValueError, UnicodeDecodeError) as exc:
            raise CellLogError(f"{path}:{number}: not a cross-evaluation cell: {exc}") from exc
    return records, lines


class CellLog:
    """The append-only cell log; ``cells`` maps each key to its record (a later line wins)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        records, lines = _parse(self.path)
        self._file = AppendLog(self.path, lines)
        self.torn_bytes = self._file.torn_bytes
        self.cells: dict[str, CellRecord] = {r.key: r for r in records}

    def append(self, record: CellRecord) -> None:
        if self._file.closed:
            raise CellLogError(f"{self.path}: log is closed")
        self._file.append(json.dumps(record.to_dict(), allow_nan=False, separators=(",", ":")))
        self.cells[record.key] = record

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> CellLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
