"""The baselines BO is measured against, with the same budget, evaluator and constraint.

- ``RandomProposer``: the feasible scrambled Sobol stream; slot ``i`` gets point ``i``.
- ``CmaesProposer``: CMA-ES (the ``cma`` package) on the unit cube with its bound handling, from
  the cube's centre (the middle of every range, a 40 deg slow arc) with sigma0 = 0.25 and the
  default population (9 for 7 parameters). Points breaking the slow-arc constraint are redrawn
  (as ``cma``'s own ``ask_and_eval`` does), then repaired if 100 draws all fail. A generation is
  told when all its members have finished; a failed member is ranked last (CMA-ES only uses ranks).
  Sampling uses a private ``numpy`` generator seeded from the run's seed, so the search is
  reproducible and a resumed run replays the log through the same generations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from .errors import ResumeError
from .objectives import Objective
from .proposal import Suggestion
from .runlog import TrialRecord
from .space import DIM, FeasibleSobol, is_feasible, repair


class RandomProposer:
    """Quasi-random search: slot i is evaluated at the i-th feasible Sobol point."""

    method = "random"

    def __init__(self, objective: Objective, seed: int) -> None:
        self.objective = objective
        self._sobol = FeasibleSobol(seed)

    def suggest(self, slots: Sequence[int], pending: Sequence[Sequence[float]]) -> list[Suggestion]:
        return [Suggestion(self._sobol.point(i), {"method": self.method, "kind": "sobol", "sobol_index": i})
                for i in slots]

    def observe(self, record: TrialRecord) -> None:
        pass


class CmaesProposer:
    """CMA-ES in generations; single objective only."""

    method = "cmaes"
    SIGMA0 = 0.25
    MAX_REDRAWS = 100
    #: Matching tolerance when a resumed run checks the log against the replayed generation.
    REPLAY_TOL = 1e-9

    def __init__(self, objective: Objective, seed: int, sigma0: float = SIGMA0, popsize: int | None = None) -> None:
        if objective.is_multi:
            raise ValueError("CMA-ES optimises one objective; use --method bo or random for pareto")
        import cma
        import numpy as np

        self.objective = objective
        self._np = np
        self._rng = np.random.default_rng(seed)
        options: dict[str, Any] = {
            "bounds": [0.0, 1.0],
            "seed": float("nan"),  # sampling goes through our own generator, not numpy's global one
            "randn": lambda *shape: self._rng.standard_normal(shape),
            "verbose": -9, "verb_log": 0, "verb_disp": 0,
        }
        if popsize is not None:
            options["popsize"] = popsize
        self._es = cma.CMAEvolutionStrategy([0.5] * DIM, sigma0, options)
        self.popsize = int(self._es.popsize)
        self.generation = 0
        self._members: list[Any] = []
        self._repaired: list[bool] = []
        self._handed: set[int] = set()
        self._values: dict[int, float | None] = {}
        self._ask_generation()

    def _ask_generation(self) -> None:
        members, repaired = [], []
        for x in self._es.ask():
            draws = 0
            while not is_feasible(x) and draws < self.MAX_REDRAWS:
                x = self._es.ask(1)[0]
                draws += 1
            fixed = not is_feasible(x)
            if fixed:
                # cma looks the genotype up by the phenotype it handed out; a repaired point is an
                # injected one, which cma supports.
                x = self._np.array(repair(x))
            members.append(x)
            repaired.append(fixed)
        self._members, self._repaired = members, repaired
        self._handed, self._values = set(), {}

    def suggest(self, slots: Sequence[int], pending: Sequence[Sequence[float]]) -> list[Suggestion]:
        out = []
        free = [k for k in range(self.popsize) if k not in self._handed]
        for _, member in zip(slots, free):
            self._handed.add(member)
            x = tuple(float(v) for v in self._members[member])
            out.append(Suggestion(x, {"method": self.method, "kind": "cmaes", "generation": self.generation,
                                      "member": member, "sigma": float(self._es.sigma),
                                      "repaired": self._repaired[member]}))
        return out

    def observe(self, record: TrialRecord) -> None:
        generation = record.proposal.get("generation")
        member = record.proposal.get("member")
        if generation != self.generation or not isinstance(member, int) or not 0 <= member < self.popsize:
            raise ResumeError(f"trial {record.index}: CMA-ES generation {generation!r} member {member!r} does not "
                              f"follow the replayed search (now at generation {self.generation}); the log was not "
                              "written by this method and seed")
        expected = self._members[member]
        if max(abs(a - b) for a, b in zip(record.x, expected)) > self.REPLAY_TOL:
            raise ResumeError(f"trial {record.index}: its point differs from CMA-ES generation {generation} member "
                              f"{member} as replayed; the log was written by another version or seed")
        if member in self._values:
            raise ResumeError(f"trial {record.index}: CMA-ES member {member} of generation {generation} seen twice")
        self._handed.add(member)
        self._values[member] = -record.objective[0] if record.ok and record.objective else None
        if len(self._values) == self.popsize:
            self._tell()

    def _tell(self) -> None:
        finite = [v for v in self._values.values() if v is not None and math.isfinite(v)]
        worst = max(finite) if finite else 0.0
        # cma minimises: a failure ranks below every finished member of its generation.
        fitness = [self._values[k] if self._values[k] is not None else worst + 1.0 + abs(worst)
                   for k in range(self.popsize)]
        self._es.tell(self._members, fitness)
        self.generation += 1
        self._ask_generation()
