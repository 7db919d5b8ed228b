"""Bayesian optimisation with BoTorch: a GP on the unit cube, qLogNEI (one objective) or qLogNEHVI
(the speed-efficiency front), the slow-arc constraint in the acquisition optimiser.

- Initial design: the first ``n_init`` slots take the feasible Sobol points (Ax's rule,
  ``max(5, min(2 d, N / 5))``: 14 for 7 parameters and 100 trials, 5 for 20 trials).
- Model: ``SingleTaskGP`` on the unit-cube points (outcomes standardised by the model's default
  ``Standardize``; two outputs for ``pareto``). Failed trials enter at the worst value observed.
  The model sees outcomes with their low tail clipped (``objectives.clip_low_tail``: falls keep
  their rank, not their scale). Hyperparameters are refitted (``fit_gpytorch_mll``) after
  ``max(refit_every, n / 5)`` new observations and reused in between: a fit is the dearest step
  on a 2-core laptop whose cores run the trials.
- Acquisition: ``qLogNoisyExpectedImprovement`` / ``qLogNoisyExpectedHypervolumeImprovement``
  (reference point from the objective) with the trials still running as ``X_pending``; all the
  slots free at once are filled jointly (q = their number).
- Constraint: the acquisition is optimised (``optimize_acqf``, L-BFGS-B from the best of
  ``raw_samples`` random starts) on a unit box that ``space.from_box`` maps onto exactly the
  designs satisfying the slow-arc limits, so every candidate is feasible by construction. (Passing
  the limits as ``inequality_constraints`` switches BoTorch to SLSQP and polytope sampling, which
  cost 1-5 s per suggestion here, more than a trial.) Each candidate is checked against the linear
  form of the limits.
- Cost: the acquisition settings (3 restarts from 128 raw samples, 64 QMC samples, 30 L-BFGS-B
  iterations) are below BoTorch's tutorial values (10 / 512 / 128 / 200): on a 2-core laptop the
  optimiser's CPU time is taken from the trials, and these settings roughly halve it (about 0.33 s
  of CPU per batch of two instead of 0.58 s, measured in ``docs/notes/issue-7.md``).
- Determinism: every suggestion seeds torch from (seed, first slot), so the same seed with one
  worker gives the same trials.

torch and botorch are imported when this module is, which ``methods.make_proposer`` does lazily.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import torch
from botorch.acquisition import AcquisitionFunction
from botorch.acquisition.logei import qLogNoisyExpectedImprovement
from botorch.acquisition.multi_objective.logei import qLogNoisyExpectedHypervolumeImprovement
from botorch.exceptions.errors import ModelFittingError
from botorch.exceptions.warnings import BotorchWarning
from botorch.fit import fit_gpytorch_mll
from botorch.models import SingleTaskGP
from botorch.optim import optimize_acqf
from botorch.optim.initializers import initialize_q_batch
from botorch.sampling import SobolQMCNormalSampler
from gpytorch.mlls import ExactMarginalLogLikelihood

from .objectives import Objective, clip_low_tail, impute_failures
from .proposal import Suggestion
from .runlog import TrialRecord
from .space import (
    DIM,
    END,
    LOWER,
    MAX_SWEEP_DEG,
    MIN_SWEEP_DEG,
    START,
    SWEEP_MARGIN_DEG,
    UPPER,
    FeasibleSobol,
    linear_constraints,
    repair,
)

DTYPE = torch.double


def initial_design_size(dim: int, budget: int) -> int:
    """Ax's rule for the Sobol initial design, never more than the budget."""
    return max(1, min(budget, max(5, min(2 * dim, budget // 5))))


class BoProposer:
    """Asynchronous batch BO over the seven parameters."""

    method = "bo"

    def __init__(self, objective: Objective, seed: int, budget: int, n_init: int | None = None, *,
                 num_restarts: int = 3, raw_samples: int = 128, mc_samples: int = 64,
                 maxiter: int = 30, refit_every: int = 4, min_train: int = 2) -> None:
        self.objective = objective
        self.seed = int(seed)
        self.n_init = initial_design_size(DIM, budget) if n_init is None else int(n_init)
        self.num_restarts = num_restarts
        self.raw_samples = raw_samples
        self.mc_samples = mc_samples
        self.maxiter = maxiter
        self.refit_every = max(1, refit_every)
        self.min_train = max(1, min_train)
        self._sobol = FeasibleSobol(seed)
        self._x: list[tuple[float, ...]] = []
        self._y: list[tuple[float, ...] | None] = []
        self._hyper: dict[str, torch.Tensor] | None = None
        self._fitted_at: int | None = None
        self._constraints = [(torch.tensor(idx), torch.tensor(coef, dtype=DTYPE), float(rhs))
                             for idx, coef, rhs in linear_constraints()]

    # -- observations ---------------------------------------------------------------------------

    def observe(self, record: TrialRecord) -> None:
        self._x.append(tuple(record.x))
        self._y.append(tuple(record.objective) if record.ok and record.objective is not None else None)

    def _training_data(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        ys = impute_failures(self._y)
        rows = [(x, y) for x, y in zip(self._x, ys) if y is not None]
        if sum(1 for y in self._y if y is not None) < self.min_train:
            return None
        X = torch.tensor([x for x, _ in rows], dtype=DTYPE)
        Y = torch.tensor(clip_low_tail([y for _, y in rows]), dtype=DTYPE)
        return X, Y

    # -- suggestions ----------------------------------------------------------------------------

    def suggest(self, slots: Sequence[int], pending: Sequence[Sequence[float]]) -> list[Suggestion]:
        chosen: dict[int, Suggestion] = {}
        model_slots = []
        for slot in slots:
            if slot < self.n_init:
                chosen[slot] = Suggestion(self._sobol.point(slot), {"method": self.method, "kind": "sobol",
                                                                    "sobol_index": slot})
            else:
                model_slots.append(slot)
        if model_slots:
            data = self._training_data()
            if data is None:
                for slot in model_slots:
                    chosen[slot] = Suggestion(self._sobol.point(slot), {
                        "method": self.method, "kind": "sobol", "sobol_index": slot,
                        "why": f"fewer than {self.min_train} finished trials to model"})
            else:
                still_pending = list(pending) + [chosen[s].x for s in sorted(chosen)]
                points, info = self._model_suggest(data, len(model_slots), still_pending, model_slots[0])
                for slot, x in zip(model_slots, points):
                    chosen[slot] = Suggestion(x, info)
        return [chosen[s] for s in slots]

    def _model_suggest(self, data: tuple[torch.Tensor, torch.Tensor], q: int,
                       pending: Sequence[Sequence[float]], key_slot: int) -> tuple[list[tuple[float, ...]], dict]:
        key = self.seed * 1_000_003 + key_slot
        torch.manual_seed(key)
        X, Y = data
        X_pending = torch.tensor([list(p) for p in pending], dtype=DTYPE) if pending else None
        with warnings.catch_warnings():
            # BoTorch warns about optimiser restarts and ill-conditioning it already handles.
            warnings.simplefilter("ignore", category=BotorchWarning)
            warnings.simplefilter("ignore", category=RuntimeWarning)
            model, refit = self._model(X, Y)
            sampler = SobolQMCNormalSampler(sample_shape=torch.Size([self.mc_samples]), seed=key)
            if self.objective.is_multi:
                acq: Any = qLogNoisyExpectedHypervolumeImprovement(
                    model=model, ref_point=list(self.objective.ref_point), X_baseline=X, sampler=sampler,
                    prune_baseline=True, X_pending=X_pending)
                name = "qLogNEHVI"
            else:
                acq = qLogNoisyExpectedImprovement(model=model, X_baseline=X, sampler=sampler,
                                                   prune_baseline=True, X_pending=X_pending)
                name = "qLogNEI"
            candidates = self._optimize(acq, q)
        points = [repair(tuple(float(v) for v in row)) for row in candidates]
        info = {"method": self.method, "kind": "model", "acquisition": name, "q": q,
                "pending": 0 if X_pending is None else int(X_pending.shape[0]), "train": int(X.shape[0]),
                "refit": refit}
        return points, info

    def refit_due(self, n: int) -> bool:
        """Refit after ``max(refit_every, n_at_last_fit / 5)`` new observations: the
        hyperparameters settle as data accumulates, and each fit costs about half a second."""
        if self._hyper is None or self._fitted_at is None:
            return True
        return n - self._fitted_at >= max(self.refit_every, self._fitted_at // 5)

    def _model(self, X: torch.Tensor, Y: torch.Tensor) -> tuple[SingleTaskGP, bool]:
        model = SingleTaskGP(X, Y)
        refit = self.refit_due(len(self._x))
        if refit:
            mll = ExactMarginalLogLikelihood(model.likelihood, model)
            try:
                fit_gpytorch_mll(mll)
            except ModelFittingError:
                pass  # keep the prior-initialised hyperparameters; the next refit tries again
            self._hyper = {k: v.detach().clone() for k, v in model.state_dict().items()
                           if not k.startswith(("outcome_transform", "input_transform"))}
            self._fitted_at = len(self._x)
        else:
            model.load_state_dict(self._hyper, strict=False)
        model.eval()
        return model, refit

    def _to_unit(self, V: torch.Tensor) -> torch.Tensor:
        """``space.from_box`` in torch (differentiable almost everywhere), for any batch shape."""
        start = LOWER[START] + V[..., START] * (UPPER[START] - LOWER[START])
        span_end = UPPER[END] - LOWER[END]
        lo = ((start + MIN_SWEEP_DEG + SWEEP_MARGIN_DEG - LOWER[END]) / span_end).clamp(min=0.0)
        hi = ((start + MAX_SWEEP_DEG - SWEEP_MARGIN_DEG - LOWER[END]) / span_end).clamp(max=1.0)
        U = V.clone()
        U[..., END] = lo + V[..., END] * (hi - lo)
        return U

    def _feasible_mask(self, X: torch.Tensor) -> torch.Tensor:
        ok = ((X >= 0) & (X <= 1)).all(dim=-1)
        for idx, coef, rhs in self._constraints:
            ok &= (X[..., idx] * coef).sum(dim=-1) >= rhs - 1e-9
        return ok

    def _optimize(self, acq: Any, q: int) -> torch.Tensor:
        box_acq = _OnFeasibleBox(acq, self._to_unit)
        bounds = torch.stack([torch.zeros(DIM, dtype=DTYPE), torch.ones(DIM, dtype=DTYPE)])
        raw = torch.rand(self.raw_samples, q, DIM, dtype=DTYPE)
        with torch.no_grad():
            values = torch.cat([box_acq(chunk) for chunk in raw.split(128)])
        starts, _ = initialize_q_batch(raw, values, self.num_restarts)
        V, _ = optimize_acqf(box_acq, bounds, q=q, num_restarts=self.num_restarts,
                             batch_initial_conditions=starts, options={"maxiter": self.maxiter},
                             retry_on_optimization_warning=False)
        U = self._to_unit(V.detach())
        if not bool(self._feasible_mask(U).all()):  # pragma: no cover - from_box makes this unreachable
            raise AssertionError("the acquisition optimiser left the feasible set")
        return U


class _OnFeasibleBox(AcquisitionFunction):
    """An acquisition function read through ``space.from_box``: optimising it over the unit box
    with plain bounds searches exactly the designs that satisfy the slow-arc constraint."""

    def __init__(self, acq: AcquisitionFunction, to_unit: Any) -> None:
        super().__init__(model=acq.model)
        self.acq = acq
        self.to_unit = to_unit

    def forward(self, X: torch.Tensor) -> torch.Tensor:
        return self.acq(self.to_unit(X))
