"""The search methods by name, and the one place that builds a proposer (importing it lazily)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from .objectives import Objective
from .proposal import Proposer
from .runlog import TrialRecord

METHODS = ("bo", "random", "cmaes")


def check_method(method: str, objective: Objective) -> None:
    """Raise ``ValueError`` (a message for the user) if the method cannot run this objective."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if method == "cmaes" and objective.is_multi:
        raise ValueError("CMA-ES optimises a single objective; for pareto use --method bo or --method random")


def make_proposer(method: str, objective: Objective, seed: int, budget: int,
                  history: Iterable[TrialRecord] = (), **options: Any) -> Proposer:
    """A proposer for ``method``, with ``history`` (finished trials in log order) observed."""
    check_method(method, objective)
    proposer: Proposer
    if method == "bo":
        from .bo import BoProposer

        proposer = BoProposer(objective, seed, budget, **options)
    elif method == "random":
        from .baselines import RandomProposer

        proposer = RandomProposer(objective, seed)
    else:
        from .baselines import CmaesProposer

        proposer = CmaesProposer(objective, seed, **options)
    for record in history:
        proposer.observe(record)
    return proposer
