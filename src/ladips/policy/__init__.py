"""The policy class: a contextual mixture of linear-Gaussian sub-policies with softmax gating."""

from .features import linear_features, n_quadratic_features, quadratic_features
from .mixture import GaussianMixturePolicy

__all__ = ["GaussianMixturePolicy", "linear_features", "n_quadratic_features", "quadratic_features"]
