"""Contextual MORE (Abdolmaleki et al., NeurIPS 2015; Tangkaratt et al., 2017; docs/algorithms.md §4).

One Gaussian sub-policy π(θ|x) = N(θ|A ψ(x), Σ), updated by the sub-policy step of
:mod:`ladips.learners.subpolicy` (docs/algorithms.md §2): the KL bound ξ and the entropy drop h per
update, on a quadratic reward model. It is LaDiPS with K = 1, where the gating has nothing to learn.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..policy import GaussianMixturePolicy
from .base import Batch, Learner
from .gating import unchanged_gating
from .params import POSITIVE, HyperParameters, Range, param
from .subpolicy import MIN_ESS, step_metrics, update_subpolicies

__all__ = ["ContextualMORE", "ContextualMOREParams"]


@dataclass(frozen=True)
class ContextualMOREParams(HyperParameters):
    """Hyper-parameters of :class:`ContextualMORE` (and of the sub-policy layer of LaDiPS)."""

    xi: float = param(1.0, "ξ, bound on the expected KL of each sub-policy update", POSITIVE)
    h: float = param(2.0, "h, a sub-policy's entropy may drop by at most h per update", POSITIVE)
    ridge: float = param(1e-6, "ridge of the regressions, on standardised features", POSITIVE)
    tol: float = param(
        1e-3, "tolerance of the bound checks (relative KL, absolute entropy)", POSITIVE
    )
    min_ess: float | None = param(
        None,
        f"starvation threshold on the ESS of a fit's weights (default {MIN_ESS:g})",
        Range(0.0),
    )


class ContextualMORE(Learner):
    """Contextual MORE on a single-component (K = 1) policy (docs/algorithms.md §4).

    Built like every :class:`~ladips.learners.base.Learner`: ``ContextualMORE(policy, params=None, *,
    max_samples=0, nonfinite="raise", **overrides)``, the hyper-parameters in :class:`ContextualMOREParams`
    (defaults, ranges and meaning), single ones overridden by keyword.
    ``tell`` returns the metrics of LaDiPS for K = 1 (docs/algorithms.md §8.1).
    """

    Params: ClassVar[type[HyperParameters]] = ContextualMOREParams

    @property
    def params(self) -> ContextualMOREParams:
        """The hyper-parameters (a frozen ``Params`` object)."""
        return self._params

    def _check_params(self, policy: GaussianMixturePolicy) -> None:
        if policy.n_components != 1:
            raise ValueError(
                f"policy must have K = 1 component for ContextualMORE, got {policy.n_components}"
            )
        self._warm_start = np.ones((1, 2))  # the last (η, ω): the first start of the next dual
        self._min_ess = MIN_ESS if self.params.min_ess is None else self.params.min_ess

    @property
    def min_ess(self) -> float:
        """The starvation threshold in force (``params.min_ess`` or its default)."""
        return self._min_ess

    def update(self, batch: Batch) -> tuple[GaussianMixturePolicy, dict[str, Any]]:
        old, p = self.policy, self.params
        log_gating = batch.gating_log_probs(old)  # log q(j|x) = 0 for K = 1
        new, _, sub = update_subpolicies(
            old,
            batch,
            log_gating,
            self._warm_start,
            xi=p.xi,
            h=p.h,
            ridge=p.ridge,
            tol=p.tol,
            min_ess=self.min_ess,
        )
        gating = unchanged_gating(1)
        return new, step_metrics(old, new, batch, log_gating, sub, gating)
