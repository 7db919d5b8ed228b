"""Which trials a study keeps: the best one (for two objectives the knee of the front) and the front.

Apart from ``study`` so that the report, which draws the front, needs nothing of the study's run.
"""

from __future__ import annotations

from collections.abc import Sequence

from .objectives import Objective, knee_index, pareto_indices
from .runlog import TrialRecord


def _scored(records: Sequence[TrialRecord]) -> list[TrialRecord]:
    return sorted((r for r in records if r.ok and r.objective is not None), key=lambda r: r.index)


def best_record(records: Sequence[TrialRecord], objective: Objective) -> TrialRecord | None:
    """Highest objective (lowest index on ties); for ``pareto`` the knee of the front."""
    ok = _scored(records)
    if not ok:
        return None
    if objective.is_multi:
        return ok[knee_index([r.objective for r in ok])]
    return max(ok, key=lambda r: (r.objective[0], -r.index))


def front_records(records: Sequence[TrialRecord]) -> list[TrialRecord]:
    """The non-dominated trials, in trial order."""
    ok = _scored(records)
    return [ok[i] for i in pareto_indices([r.objective for r in ok])]
