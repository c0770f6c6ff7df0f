r"""A MORE step with a fixed entropy bonus, from weighted samples (docs/algorithms.md §11.3).

max E[r] + b H(π) s.t. KL(π ‖ q) ≤ ε, H(π) ≥ β′ has the Lagrangian of the sub-policy step of
:mod:`ladips.learners.subpolicy` without the bonus with ω + b in place of ω and ω ≥ 0, so its
closed form is that step's with τ = η + ω + b: :class:`BonusProblem` is that step's dual with ω
floored at b, and :func:`more_step` fits the reward model and solves it. SVSL's context step
(ψ = (1): a Gaussian without context, bonus β) and expert step (ψ = (c, 1), bonus α) are both
:func:`more_step`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._regression import weighted_moments
from .subpolicy import (
    SubpolicyProblem,
    fit_quadratic_model,
    solve_subpolicy,
)

__all__ = ["BonusProblem", "clip_covariance", "more_step"]

_LOG_2PI = np.log(2.0 * np.pi)


@dataclass(frozen=True)
class BonusProblem(SubpolicyProblem):
    """The sub-policy dual of max E[r] + b H(π) s.t. KL ≤ ξ, H ≥ β: ω ≥ b (docs/algorithms.md §11.3).

    ``bonus`` b is in standardised reward units. The reduced dual's ω*(η) = max(τ − η, b); the
    two-variable fallback of :func:`solve_subpolicy` searches ω ≥ 0, and its result is accepted
    by the same bound check.
    """

    bonus: float = 0.0

    @property
    def omega_floor(self) -> float:
        """b: ω*(η) moves with η only above it (there ∂ω*/∂η = 0), so the curvature of
        :meth:`~SubpolicyProblem.reduced_slope` at the floor is that of ω fixed."""
        return self.bonus


def more_step(
    mean_map: np.ndarray,
    chol: np.ndarray,
    z: np.ndarray,
    targets: np.ndarray,
    psi: np.ndarray,
    *,
    kl_bound: float,
    entropy_bound: float,
    bonus: float,
    ridge: float,
    tol: float,
    warm: np.ndarray,
    weights: np.ndarray | None = None,
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[float, float]] | None:
    """One MORE step on a Gaussian N(A ψ, L Lᵀ) from weighted samples.

    Parameters
    ----------
    mean_map : array, shape (d, p)
        A; ``z[:, :d]`` are the samples of the Gaussian, ``z[:, d:]`` their contexts.
    chol : array, shape (d, d)
    z : array, shape (n, d + dx)
    targets : array, shape (n,)
    psi : array, shape (n, p)
        ψ of the contexts (ones (n, 1) for a Gaussian without context).
    kl_bound, entropy_bound, bonus, ridge, tol
        ε, the entropy bound, the entropy bonus (raw reward units), the ridge and the check
        tolerance.
    warm : array, shape (2,)
        The last (η, ω), the first start.
    weights : array, shape (n,), optional
        Non-negative sample weights (the importance weights of reused samples), normalised here;
        default uniform. They weigh the reward model's fit, the targets' scale and the context
        moments of the expected KL.

    Returns
    -------
    ((A′, Σ′), (η, ω)), or None if the dual has no solution that meets the bounds.
    """
    n = targets.shape[0]
    w = np.full(n, 1.0 / n) if weights is None else weights / weights.sum()
    model = fit_quadratic_model(z, targets, w, ridge)
    scale = float(weighted_moments(targets, w)[1])
    moments = (psi * w[:, None]).T @ psi
    base = SubpolicyProblem.build(mean_map, chol, model, moments, kl_bound, entropy_bound)
    problem = BonusProblem(**vars(base), bonus=bonus / scale)
    solution = solve_subpolicy(problem, warm, tol)
    return None if solution is None else (solution[0], solution[1])


def clip_covariance(
    mean: np.ndarray,
    cov: np.ndarray,
    old: tuple[np.ndarray, np.ndarray, float],
    *,
    std_range: tuple[float, float],
    kl_bound: float,
    entropy_bound: float,
    tol: float,
) -> tuple[np.ndarray, bool]:
    """``cov`` with its eigenvalues clipped to [σ_min², σ_max²] if N(mean, clipped) still meets
    KL(· ‖ old) ≤ ε and H ≥ β′ (docs/algorithms.md §11.4).

    Parameters
    ----------
    mean : array, shape (d,)
    cov : array, shape (d, d)
        The step's result.
    old : (mean (d,), precision (d, d), log det covariance)
        The distribution before the step.
    std_range : (σ_min, σ_max)
    kl_bound, entropy_bound, tol
        ε, β′ and the check's tolerance (relative on the KL, absolute on the entropy).

    Returns
    -------
    (covariance (d, d), clipped): the clipped covariance and True, or ``cov`` and False if no
    eigenvalue is outside the range or the clipped distribution breaks a bound.
    """
    lam, V = np.linalg.eigh(cov)
    low, high = std_range[0] ** 2, std_range[1] ** 2
    if np.all((lam >= low) & (lam <= high)):
        return cov, False
    S_clip = (V * np.clip(lam, low, high)) @ V.T
    S_clip = 0.5 * (S_clip + S_clip.T)
    old_mean, prec, old_logdet = old
    logdet = float(np.sum(np.log(np.clip(lam, low, high))))
    diff = mean - old_mean
    d = mean.shape[0]
    kl = 0.5 * (np.sum(prec * S_clip) + diff @ prec @ diff - d + old_logdet - logdet)
    entropy = 0.5 * (logdet + d * (_LOG_2PI + 1.0))
    ok = kl <= kl_bound * (1 + tol) and entropy >= entropy_bound - tol
    return (S_clip, True) if ok else (cov, False)
