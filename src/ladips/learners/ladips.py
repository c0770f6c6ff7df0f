"""LaDiPS — Layered Direct Policy Search (End, Akrour, Peters, Neumann, ICRA 2017).

One update learns layer by layer from the samples (x_i, θ_i, r_i) of the old mixture policy q
(docs/algorithms.md §2, §3):

1. **Sub-policy layer** (:func:`~ladips.learners.subpolicy.update_subpolicies`): for j = 1..K in
   sequence, a contextual MORE step on component j with the weights
   w_i = q(j|x_i, θ_i)^p · b_i · c_i, the responsibility computed with components 1..j−1 already
   updated: E_j KL(π_j‖q_j) ≤ ξ and H(π_j) ≥ H(q_j) − h.
2. **Gating layer** (:func:`~ladips.learners.gating.update_gating`): with the updated sub-policies,
   reward models R_j(x) = ρ̄_jᵀ φ(x) and the closed form ρ*_j = (η ρ_j + ρ̄_j)/(η + ω), with
   mean KL(π(·|x)‖q(·|x)) ≤ ε and mean entropy H(π(·|x)) ≥ α.

Every bound is checked on the new policy itself (docs/algorithms.md §8.1); a component or a gating
whose dual fails at every start keeps its parameters; starvation is decided on the ESS of the
weights a fit uses (docs/algorithms.md §7).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..policy import GaussianMixturePolicy
from .base import Batch, InfeasibleGatingWarning, Learner
from .gating import update_gating
from .more import ContextualMOREParams
from .params import POSITIVE, HyperParameters, Range, param
from .subpolicy import MIN_ESS, step_metrics, update_subpolicies

__all__ = ["MIN_ESS", "LaDiPS", "LaDiPSParams"]


@dataclass(frozen=True)
class LaDiPSParams(ContextualMOREParams):
    """Hyper-parameters of :class:`LaDiPS`: those of the sub-policy layer
    (:class:`~ladips.learners.more.ContextualMOREParams`) and of the gating layer (defaults: the
    paper's reaching setting with α = 0)."""

    epsilon: float = param(0.5, "ε, bound on the expected KL of the gating update", POSITIVE)
    alpha: float = param(
        0.0, "α ∈ [0, ln K], lower bound on the gating's mean entropy (0: off)", Range(0.0)
    )
    responsibility_power: float = param(
        1.0, "p, power of the responsibilities in the sub-policy weights (paper: 1)", Range(0.0)
    )


class LaDiPS(Learner):
    """Layered Direct Policy Search on a mixture policy (docs/algorithms.md §2, §3).

    Built like every :class:`~ladips.learners.base.Learner`: ``LaDiPS(policy, params=None, *,
    max_samples=0, nonfinite="raise", **overrides)``, the hyper-parameters in :class:`LaDiPSParams`
    (defaults, ranges and meaning), single ones overridden by keyword.
    ``tell`` returns the core metrics and ``eta``, ``omega``, ``tries`` per component,
    ``gating_eta``, ``gating_omega``, ``gating_ess``, ``gating_starved`` (docs/algorithms.md §8.1).
    """

    Params: ClassVar[type[HyperParameters]] = LaDiPSParams

    @property
    def params(self) -> LaDiPSParams:
        """The hyper-parameters (a frozen ``Params`` object)."""
        return self._params

    def _check_params(self, policy: GaussianMixturePolicy) -> None:
        log_k = np.log(policy.n_components)
        if self.params.alpha > log_k * (1 + 1e-12):
            raise ValueError(
                f"alpha must be in [0, ln K] = [0, {log_k:.4g}] for K = {policy.n_components}, "
                f"got {self.params.alpha:.4g}"
            )
        # the last (η, ω) of each dual: the first starting point of its next one
        self._warm_start = np.ones((policy.n_components, 2))
        self._gating_warm_start = np.full(2, np.nan)
        self._min_ess = MIN_ESS if self.params.min_ess is None else self.params.min_ess
        self._warned_infeasible = False

    @property
    def min_ess(self) -> float:
        """The starvation threshold in force (``params.min_ess`` or its default)."""
        return self._min_ess

    def _warn_infeasible(self, old: GaussianMixturePolicy, batch: Batch) -> None:
        """Warn, once per learner, that the entropy bound α was out of reach of the gating step."""
        if self._warned_infeasible:
            return
        self._warned_infeasible = True
        warnings.warn(
            f"LaDiPS: the gating's mean entropy {old.gating_entropy(batch.contexts):.4g} is below "
            f"alpha = {self.params.alpha:.4g} by more than one step within epsilon = "
            f"{self.params.epsilon:.4g} can recover; the gating takes the highest-entropy gating "
            "inside the KL bound instead until the bound is within reach (docs/algorithms.md §3.3)",
            InfeasibleGatingWarning,
            stacklevel=4,
        )

    def update(self, batch: Batch) -> tuple[GaussianMixturePolicy, dict[str, Any]]:
        old, p = self.policy, self.params
        log_gating = batch.gating_log_probs(old)  # q(j|x_i), used by both layers
        mid, log_density, sub = update_subpolicies(
            old,
            batch,
            log_gating,
            self._warm_start,
            xi=p.xi,
            h=p.h,
            ridge=p.ridge,
            tol=p.tol,
            min_ess=self.min_ess,
            power=p.responsibility_power,
        )
        rho, gating, infeasible = update_gating(
            old,
            batch,
            log_gating,
            log_density,
            self._gating_warm_start,
            epsilon=p.epsilon,
            alpha=min(p.alpha, float(np.log(old.n_components))),
            ridge=p.ridge,
            tol=p.tol,
            min_ess=self.min_ess,
        )
        new = mid.replace(rho=rho)
        if infeasible:
            self._warn_infeasible(old, batch)
        return new, step_metrics(old, new, batch, log_gating, sub, gating)
