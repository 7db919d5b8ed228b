"""The interface every search method implements: suggest points for trial slots, observe results.

A proposer's state is a function of the records it has observed (in log order) and its seed, so a
resumed run rebuilds it by observing ``trials.jsonl`` again. ``suggest`` receives the slot indices
to fill and the unit points of trials still running (``pending``); it returns at most one
``Suggestion`` per slot, possibly fewer (CMA-ES waits for its generation to finish).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from .runlog import TrialRecord


@dataclass(frozen=True)
class Suggestion:
    """A feasible unit-cube point and how it was chosen (logged as the trial's ``proposal``)."""

    x: tuple[float, ...]
    proposal: Mapping[str, Any] = field(default_factory=dict)


class Proposer(Protocol):
    method: str

    def suggest(self, slots: Sequence[int], pending: Sequence[Sequence[float]]) -> list[Suggestion]:
        ...

    def observe(self, record: TrialRecord) -> None:
        ...
