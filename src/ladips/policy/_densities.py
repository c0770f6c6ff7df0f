r"""What every mixture policy of ladips computes the same way from its two densities.

A mixture policy π(θ|c) = Σ_k π(k|c) N(θ | μ_k(c), Σ_k) supplies the gating log π(k|c)
(``gating_log_probs``), the component densities (``component_log_probs``) and its groups' mask
(``group_mask``); :class:`MixtureDensities` derives from them the joint log densities, the mixture
density, the responsibilities, the gating probabilities and the active set, in log space
(log-sum-exp). :class:`~ladips.policy.mixture.GaussianMixturePolicy` (softmax gating) and
:class:`~ladips.policy.local_experts.LocalExpertsPolicy` (Bayes gating) are both one.
"""

from __future__ import annotations

import numpy as np

from .._math import logsumexp

__all__ = ["ACTIVE_THRESHOLD", "MixtureDensities", "draw_components"]

ACTIVE_THRESHOLD = 0.01
"""A sub-policy is *active* on a set of contexts if its mean gating probability is at least this."""


def draw_components(probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One index per row of ``probs`` (n, K) by inversion of the cumulative sums (one uniform per
    row), int array (n,)."""
    n: int = probs.shape[0]
    cdf = np.cumsum(probs, axis=1)
    u = rng.random(n)[:, None] * cdf[:, -1:]
    return np.minimum((cdf <= u).sum(axis=1), probs.shape[1] - 1).astype(np.intp)


class MixtureDensities:
    """Joint densities, mixture density, responsibilities and activity of a mixture policy.

    A subclass defines ``gating_log_probs(contexts)`` (n, K), ``component_log_probs(contexts,
    thetas)`` (n, K) and ``group_mask(components, n)`` ((n, K) bool or None).
    """

    def gating_log_probs(self, contexts: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def component_log_probs(self, contexts: np.ndarray, thetas: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def group_mask(self, components: np.ndarray | None, n: int) -> np.ndarray | None:
        raise NotImplementedError

    def gating_probs(self, contexts: np.ndarray) -> np.ndarray:
        """π(k|c_i), shape (n, K); rows sum to one."""
        return np.exp(self.gating_log_probs(contexts))

    def joint_log_probs(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray | None = None
    ) -> np.ndarray:
        """log π(k|c_i) + log N(θ_i|μ_k(c_i), Σ_k), shape (n, K).

        With several groups, ``components`` (n,) is required and entries of components outside
        sample i's group are −inf.
        """
        joint = self.gating_log_probs(contexts) + self.component_log_probs(contexts, thetas)
        mask = self.group_mask(components, joint.shape[0])
        return joint if mask is None else np.where(mask, joint, -np.inf)

    def log_prob(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray | None = None
    ) -> np.ndarray:
        """Mixture log density log π(θ_i|c_i), shape (n,) (over sample i's group with several)."""
        return logsumexp(self.joint_log_probs(contexts, thetas, components), axis=1)

    def responsibilities(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray | None = None
    ) -> np.ndarray:
        """π(k|c_i, θ_i), shape (n, K); rows sum to one (zero outside sample i's group)."""
        joint = self.joint_log_probs(contexts, thetas, components)
        return np.exp(joint - logsumexp(joint, axis=1, keepdims=True))

    def active(self, contexts: np.ndarray, threshold: float = ACTIVE_THRESHOLD) -> np.ndarray:
        """bool (K,): mean gating probability over ``contexts`` ≥ ``threshold``."""
        return self.gating_probs(contexts).mean(axis=0) >= threshold
