"""The campaign's tables: the paper's (per terrain EOP, SOP and nominal), the cross-evaluation
matrix, and ``summary.md`` that puts them together with the designs and the studies.

The paper's table is read from the studies' logs: a study's best trial (its metrics as logged) and
the nominal robot's trial on the same terrain and seed (the study's ``nominal.json``). The
cross-evaluation matrix is read from ``crosseval.jsonl`` (means over each terrain's seeds).
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.opt.runlog import finite_number
from shared.schema import PARAMETERS

from .crosseval import NOMINAL, CrossMatrix

EFFICIENCY = "efficiency_m_per_j"
SPEED = "speed_mps"

SUMMARY_COLUMNS = ("terrain", "eop_efficiency_m_per_j", "eop_speed_mps", "eop_fell", "eop_trial",
                   "sop_efficiency_m_per_j", "sop_speed_mps", "sop_fell", "sop_trial",
                   "nominal_efficiency_m_per_j", "nominal_speed_mps", "nominal_fell",
                   "eop_over_nominal_efficiency", "sop_over_nominal_speed")


def _ratio(a: Any, b: Any) -> float | None:
    a, b = finite_number(a), finite_number(b)
    if a is None or not b:
        return None
    return a / b


@dataclass(frozen=True)
class PaperRow:
    """One terrain of the paper's table: the metrics of the EOP's and SOP's best trials and of the
    nominal on the same terrain and seed (None where that study is not part of the campaign or
    produced nothing)."""

    terrain: str
    eop: Mapping[str, Any] | None
    sop: Mapping[str, Any] | None
    nominal: Mapping[str, Any] | None
    eop_trial: int | None = None
    sop_trial: int | None = None
    #: The robust selection of the returned design: mean, std, min over its jittered copies.
    eop_robust: Mapping[str, Any] | None = None
    sop_robust: Mapping[str, Any] | None = None

    @property
    def eop_ratio(self) -> float | None:
        """EOP efficiency / nominal efficiency (the paper's improvement ratio)."""
        return _ratio((self.eop or {}).get(EFFICIENCY), (self.nominal or {}).get(EFFICIENCY))

    @property
    def sop_ratio(self) -> float | None:
        """SOP speed / nominal speed."""
        return _ratio((self.sop or {}).get(SPEED), (self.nominal or {}).get(SPEED))

    def csv_row(self) -> dict[str, Any]:
        def get(m: Mapping[str, Any] | None, key: str) -> Any:
            if m is None:
                return ""
            value = m.get(key)
            if key == "fell":
                return "" if value is None else int(bool(value))
            value = finite_number(value)
            return "" if value is None else repr(value)

        ratio = lambda r: "" if r is None else repr(r)  # noqa: E731
        return {"terrain": self.terrain,
                "eop_efficiency_m_per_j": get(self.eop, EFFICIENCY), "eop_speed_mps": get(self.eop, SPEED),
                "eop_fell": get(self.eop, "fell"), "eop_trial": "" if self.eop_trial is None else self.eop_trial,
                "sop_efficiency_m_per_j": get(self.sop, EFFICIENCY), "sop_speed_mps": get(self.sop, SPEED),
                "sop_fell": get(self.sop, "fell"), "sop_trial": "" if self.sop_trial is None else self.sop_trial,
                "nominal_efficiency_m_per_j": get(self.nominal, EFFICIENCY),
                "nominal_speed_mps": get(self.nominal, SPEED), "nominal_fell": get(self.nominal, "fell"),
                "eop_over_nominal_efficiency": ratio(self.eop_ratio), "sop_over_nominal_speed": ratio(self.sop_ratio)}


def fmt(value: Any, digits: int = 4) -> str:
    value = finite_number(value)
    return "-" if value is None else f"{value:.{digits}g}"


def fmt_ratio(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}x"


def _cell(metrics: Mapping[str, Any] | None, key: str) -> str:
    if metrics is None:
        return "-"
    text = fmt(metrics.get(key))
    return text + (" (fell)" if metrics.get("fell") and text != "-" else "")


def paper_table_markdown(rows: Sequence[PaperRow]) -> list[str]:
    lines = ["| terrain | EOP efficiency (m/J) | EOP speed (m/s) | SOP efficiency (m/J) | SOP speed (m/s) "
             "| nominal efficiency (m/J) | nominal speed (m/s) | EOP / nominal efficiency | SOP / nominal speed |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.terrain} | {_cell(r.eop, EFFICIENCY)} | {fmt(_get(r.eop, SPEED))} "
                     f"| {fmt(_get(r.sop, EFFICIENCY))} | {_cell(r.sop, SPEED)} "
                     f"| {fmt(_get(r.nominal, EFFICIENCY))} | {fmt(_get(r.nominal, SPEED))} "
                     f"| {fmt_ratio(r.eop_ratio)} | {fmt_ratio(r.sop_ratio)} |")
    return lines


def _get(metrics: Mapping[str, Any] | None, key: str) -> Any:
    return None if metrics is None else metrics.get(key)


def write_paper_csv(path: Path, rows: Sequence[PaperRow]) -> Path:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=SUMMARY_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow(row.csv_row())
    return path


def design_label(name: str) -> str:
    """``eop-flat`` -> ``EOP flat``; ``nominal`` stays."""
    role, _, terrain = name.partition("-")
    return f"{role.upper()} {terrain}" if terrain else name


def matrix_markdown(matrix: CrossMatrix, digits: int = 4) -> list[str]:
    """Values (and ratio to nominal); the best of each terrain in bold; the terrain's own design marked."""
    lines = ["| design | " + " | ".join(matrix.terrains) + " |", "|---" * (len(matrix.terrains) + 1) + "|"]
    for design in matrix.designs:
        cells = []
        for terrain in matrix.terrains:
            value = matrix.value(design, terrain)
            stats = matrix.cells[(design, terrain)]
            text = fmt(value, digits)
            if matrix.went_back(design, terrain):
                text += " (slid back)"
            elif value is not None and design != NOMINAL:
                text += f" ({fmt_ratio(matrix.ratio(design, terrain))})"
            if stats.fell:
                text += f" fell {stats.fell}/{stats.ok}"
            if stats.failed:
                text += f" failed {stats.failed}"
            if design in matrix.best(terrain):
                text = f"**{text}**"
            if matrix.own.get(terrain) == design:
                text += " (own)"
            cells.append(text)
        lines.append(f"| {design_label(design)} | " + " | ".join(cells) + " |")
    return lines


def specialisation_lines(matrix: CrossMatrix) -> list[str]:
    out = []
    for terrain in matrix.terrains:
        own = matrix.own.get(terrain)
        if own is None:
            continue
        best = matrix.best(terrain)
        if matrix.own_is_best(terrain):
            out.append(f"- {terrain}: its own design ({design_label(own)}) is best")
        else:
            shown = ", ".join(design_label(b) for b in best) or "none (every cell failed)"
            out.append(f"- {terrain}: its own design ({design_label(own)}) is NOT best; best is {shown}")
    return out


MATRIX_COLUMNS = ("design", "terrain", "seeds", "cells_ok", "cells_failed", "cells_fell",
                  "efficiency_m_per_j_mean", "efficiency_m_per_j_min", "efficiency_m_per_j_max",
                  "speed_mps_mean", "speed_mps_min", "speed_mps_max", "mean_power_w_mean",
                  "ratio_to_nominal", "own_design", "best_on_terrain")


def write_matrix_csvs(long_path: Path, wide_path: Path, matrix: CrossMatrix) -> tuple[Path, Path]:
    """``crosseval.csv``: one row per design and terrain with every statistic; ``crosseval_matrix.csv``:
    designs x terrains of the matrix's metric (mean over seeds)."""
    def num(v: float | None) -> str:
        return "" if v is None else repr(v)

    with open(long_path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=MATRIX_COLUMNS)
        writer.writeheader()
        for design in matrix.designs:
            for terrain in matrix.terrains:
                s = matrix.cells[(design, terrain)]
                writer.writerow({
                    "design": design, "terrain": terrain, "seeds": " ".join(str(x) for x in s.seeds),
                    "cells_ok": s.ok, "cells_failed": s.failed, "cells_fell": s.fell,
                    "efficiency_m_per_j_mean": num(s.mean["efficiency_m_per_j"]),
                    "efficiency_m_per_j_min": num(s.low["efficiency_m_per_j"]),
                    "efficiency_m_per_j_max": num(s.high["efficiency_m_per_j"]),
                    "speed_mps_mean": num(s.mean["speed_mps"]), "speed_mps_min": num(s.low["speed_mps"]),
                    "speed_mps_max": num(s.high["speed_mps"]), "mean_power_w_mean": num(s.mean["mean_power_w"]),
                    "ratio_to_nominal": num(matrix.ratio(design, terrain)),
                    "own_design": int(matrix.own.get(terrain) == design),
                    "best_on_terrain": int(design in matrix.best(terrain))})
    with open(wide_path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow([f"design \\ {matrix.metric}", *matrix.terrains])
        for design in matrix.designs:
            writer.writerow([design, *(num(matrix.value(design, t)) for t in matrix.terrains)])
    return long_path, wide_path


def parameters_markdown(designs: Mapping[str, Mapping[str, Any]], nominal: Mapping[str, Any]) -> list[str]:
    """One row per design (its file's dict), the nominal first; columns the seven parameters."""
    header = "| design | " + " | ".join(f"{p.name}" for p in PARAMETERS) + " |"
    lines = [header, "|---" * (len(PARAMETERS) + 1) + "|"]
    for name, d in {NOMINAL: nominal, **designs}.items():
        values = {**d.get("gait", {}), **(d.get("morphology") or {})}
        lines.append(f"| {design_label(name)} | " + " | ".join(fmt(values.get(p.name)) for p in PARAMETERS) + " |")
    return lines
