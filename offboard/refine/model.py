"""What the refinement believes about the robot's efficiency over the gait: the simulator plus a learned gap.

With whegs printed only the four gait parameters move, and a robot trial costs a person ten
seconds and a battery's share, so the simulator's knowledge has to carry most of the weight. The
model is a GP on the robot-minus-simulator residual with the simulator as its prior mean:

    robot(g) = sim(g) + c + r(g),    r ~ GP(0, k),    observations with Gaussian noise

- ``sim(g)`` is the posterior mean of a GP (``SingleTaskGP``, outcomes standardised) fitted to
  simulated trials of the installed whegs (``SimPrior``): a smooth, cheap, differentiable stand-in
  for the simulator (a trial costs a second of CPU; an acquisition optimiser asks thousands of
  times). Its lengthscales say how fast efficiency changes with each gait parameter.
- ``c`` (a constant mean) and ``r`` are learned from the robot's trials only. ``r``'s kernel is a
  Matern 5/2 with the simulator GP's lengthscales (the gap is taken to vary on the scales the
  objective does: with 1-10 robot trials there is nothing to learn lengthscales from), its
  outputscale and the noise are fitted (``fit_gpytorch_mll``) under priors that keep them
  plausible: a gap of a few per cent that varies across the gait, trial noise of about 1 %.

Why this and not a multi-task GP (BoTorch ``MultiTaskGP``, sim and robot as two tasks): an ICM
kernel learns the sim-robot correlation and the robot task's scale from the data, and with a
handful of robot points against dozens of simulated ones that estimate is poor; a constant offset
(a motor 25 % weaker makes every gait less efficient) is exactly what the residual model gets from
its first trial, while the multi-task model has to spend trials learning the correlation first.
With no robot trial the model is the simulator; with many, the residual GP takes over where data
are. The same idea as Intelligent Trial and Error (a simulation-built prior, BO on the real robot).

Gaits are points of the unit box ``[0, 1]^4`` (``to_box`` / ``from_box`` of ``offboard.opt.space``
with the whegs held: the slow arc's limits are built into the box, so every point is a valid gait).
Proposals maximise qLogNoisyExpectedImprovement (robot trials are noisy) with ``optimize_acqf``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from gpytorch.means import Mean

from offboard.opt import space
from shared.schema import Design, Gait, Morphology, design_from_vector

GAIT_DIM = 4
DTYPE = torch.float64
#: The relative trial-to-trial noise the residual's prior expects (a noise sd of about 1 % of the efficiency).
NOISE_REL = 0.01
#: The gap's typical size relative to the efficiency (its outputscale prior's median).
GAP_REL = 0.1


def morphology_unit(morphology: Morphology) -> tuple[float, ...]:
    """The whegs' three unit coordinates (``offboard.opt.space``)."""
    return space.design_to_unit(Design(Gait(2.0, 0.42, 0.0, 40.0), morphology))[GAIT_DIM:]


def gait_to_box(gait: Gait, morphology: Morphology) -> tuple[float, ...]:
    unit = space.design_to_unit(Design(gait, morphology))
    return space.to_box(unit)[:GAIT_DIM]


def box_to_gait(v: Sequence[float], morphology: Morphology) -> Gait:
    """The gait at box point ``v`` (always valid: the box maps onto the slow arc's limits)."""
    m_unit = morphology_unit(morphology)
    # The whegs' coordinates go through the box map unchanged in effect: take the gait part only.
    unit = space.from_box(list(v) + list(space.to_box((0.5,) * GAIT_DIM + tuple(m_unit))[GAIT_DIM:]))
    values = space.unit_to_values(tuple(unit[:GAIT_DIM]) + tuple(m_unit))
    return design_from_vector(values).gait


def _tensor(rows: Sequence[Sequence[float]]) -> torch.Tensor:
    return torch.tensor([list(r) for r in rows], dtype=DTYPE)


class SimPrior:
    """The simulator's efficiency over the gait box: a GP on simulated trials of the installed whegs."""

    def __init__(self, box_points: Sequence[Sequence[float]], efficiencies: Sequence[float]) -> None:
        from botorch.fit import fit_gpytorch_mll
        from botorch.models import SingleTaskGP
        from gpytorch.mlls import ExactMarginalLogLikelihood

        if len(box_points) < 3:
            raise ValueError("the simulator prior needs at least 3 simulated gaits")
        X = _tensor(box_points)
        Y = torch.tensor([[float(y)] for y in efficiencies], dtype=DTYPE)
        self.model = SingleTaskGP(X, Y)
        fit_gpytorch_mll(ExactMarginalLogLikelihood(self.model.likelihood, self.model))
        self.model.eval()
        for p in self.model.parameters():
            p.requires_grad_(False)
        self.scale = float(Y.abs().mean())
        self.n = len(box_points)

    @property
    def lengthscales(self) -> torch.Tensor:
        return self.model.covar_module.lengthscale.detach().reshape(-1)

    def mean(self, X: torch.Tensor) -> torch.Tensor:
        """Predicted efficiency (m/J) at box points ``X`` (... x 4), differentiable in ``X``."""
        return self.model.posterior(X).mean.squeeze(-1)

    def predict(self, box_point: Sequence[float]) -> float:
        with torch.no_grad():
            return float(self.mean(_tensor([box_point]))[0])


class SimPriorMean(Mean):
    """The residual GP's mean: the simulator's prediction plus a learned constant offset."""

    def __init__(self, prior: SimPrior) -> None:
        super().__init__()
        self.prior = prior
        self.register_parameter("offset", torch.nn.Parameter(torch.zeros(1, dtype=DTYPE)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.prior.mean(x) + self.offset


@dataclass
class Surrogate:
    """The robot model: ``SimPrior`` as the mean, a GP on the residual (see the module docstring)."""

    prior: SimPrior
    model: object | None = None   # a SingleTaskGP once there are robot trials

    def fit(self, box_points: Sequence[Sequence[float]], efficiencies: Sequence[float]) -> Surrogate:
        from botorch.fit import fit_gpytorch_mll
        from botorch.models import SingleTaskGP
        from gpytorch.constraints import GreaterThan
        from gpytorch.kernels import MaternKernel, ScaleKernel
        from gpytorch.likelihoods import GaussianLikelihood
        from gpytorch.mlls import ExactMarginalLogLikelihood
        from gpytorch.priors import LogNormalPrior

        if not box_points:
            self.model = None
            return self
        X = _tensor(box_points)
        Y = torch.tensor([[float(y)] for y in efficiencies], dtype=DTYPE)
        scale = max(self.prior.scale, 1e-6)
        kernel = MaternKernel(nu=2.5, ard_num_dims=GAIT_DIM)
        kernel.lengthscale = self.prior.lengthscales
        kernel.raw_lengthscale.requires_grad_(False)
        covar = ScaleKernel(kernel, outputscale_prior=LogNormalPrior(math.log((GAP_REL * scale) ** 2), 1.0))
        covar.outputscale = (GAP_REL * scale) ** 2
        noise_var = (NOISE_REL * scale) ** 2
        likelihood = GaussianLikelihood(noise_prior=LogNormalPrior(math.log(noise_var), 1.0),
                                        noise_constraint=GreaterThan(noise_var * 1e-2))
        likelihood.noise = noise_var
        model = SingleTaskGP(X, Y, likelihood=likelihood, covar_module=covar, mean_module=SimPriorMean(self.prior),
                             outcome_transform=None)
        if len(box_points) >= 2:
            try:
                fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
            except Exception:  # noqa: BLE001 - an unfit GP keeps its prior hyperparameters, still usable
                pass
        else:
            # One trial: the offset is what it measured against the simulator; the rest stays the prior's.
            with torch.no_grad():
                model.mean_module.offset.fill_(float(Y[0, 0]) - self.prior.predict(box_points[0]))
        model.eval()
        self.model = model
        return self

    def predict(self, box_point: Sequence[float]) -> tuple[float, float]:
        """(mean, standard deviation) of the robot's efficiency at a box point."""
        if self.model is None:
            return self.prior.predict(box_point), math.nan
        with torch.no_grad():
            post = self.model.posterior(_tensor([box_point]))
            return float(post.mean.reshape(-1)[0]), float(post.variance.reshape(-1)[0].clamp_min(0.0).sqrt())

    def propose(self, seed: int, pending: Sequence[Sequence[float]] = ()) -> tuple[list[float], float]:
        """The next gait to try (box point) and its acquisition value (log NEI)."""
        from botorch.acquisition.logei import qLogNoisyExpectedImprovement
        from botorch.optim import optimize_acqf
        from botorch.sampling import SobolQMCNormalSampler

        if self.model is None:
            raise ValueError("propose needs at least one robot trial (start from the simulator's best)")
        torch.manual_seed(seed)
        X_base = self.model.train_inputs[0]
        acq = qLogNoisyExpectedImprovement(self.model, X_base, sampler=SobolQMCNormalSampler(torch.Size([128]),
                                                                                                seed=seed),
                                           X_pending=_tensor(pending) if pending else None, prune_baseline=True)
        bounds = torch.stack([torch.zeros(GAIT_DIM, dtype=DTYPE), torch.ones(GAIT_DIM, dtype=DTYPE)])
        candidate, value = optimize_acqf(acq, bounds=bounds, q=1, num_restarts=8, raw_samples=256,
                                         options={"maxiter": 100, "seed": seed})
        return [float(v) for v in candidate.reshape(-1)], float(value)
