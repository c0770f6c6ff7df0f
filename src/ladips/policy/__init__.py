"""The policy classes: a contextual mixture of linear-Gaussian sub-policies with softmax gating, and
SVSL's local mixture of experts with a context distribution per component."""

from .features import linear_features, n_quadratic_features, quadratic_features
from .local_experts import ComponentStart, LocalExpertsPolicy, as_mixture, policy_from_arrays
from .mixture import ACTIVE_THRESHOLD, GaussianMixturePolicy

__all__ = [
    "ACTIVE_THRESHOLD",
    "ComponentStart",
    "GaussianMixturePolicy",
    "LocalExpertsPolicy",
    "as_mixture",
    "linear_features",
    "n_quadratic_features",
    "policy_from_arrays",
    "quadratic_features",
]
