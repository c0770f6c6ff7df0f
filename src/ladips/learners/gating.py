r"""The gating step of LaDiPS (docs/algorithms.md §3).

With the updated sub-policies π_j fixed, per-component reward models R_j(x) = ρ̄_jᵀ φ(x) are fitted
with the weights π_j(θ_i|x_i) · c_i (:func:`fit_gating_models`, §3.1), and the gating's KL- and
entropy-bounded problem is solved through its dual (:func:`gating_dual`, §3.2), whose minimiser
gives the closed form ρ*_j = (η ρ_j + ρ̄_j)/(η + ω). The dual is minimised by a projected Newton
method on its analytic Hessian (:func:`gating_dual_hessian`, :func:`~ladips.learners._dual.box_newton`),
first from its last (η, ω) — accepted only if the result also satisfies complementary slackness —
then from fixed starts, until the new gating passes the checks of §8.1 (KL ≤ ε(1+tol), mean entropy
≥ α − tol); should none pass, L-BFGS-B from the fixed starts. If none does because the problem has
no feasible point — the gating's entropy is further below
α than one step inside the KL ball can recover — the gating takes the highest-entropy gating inside
the KL ball instead, ρ′ = tρ (:func:`max_entropy_scale`, §3.3); otherwise it keeps its parameters
(``gating_failed``).

A gating model whose weights have an ESS below ``min_ess`` is *starved* and set to the mean of the
fitted models (§7), so that the entropy bound α alone moves its share.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from .._math import (
    effective_sample_size,
    log_softmax,
    normalised_exp,
    weighted_outer_sums,
)
from ..policy import GaussianMixturePolicy, quadratic_features
from ..policy.mixture import gating_kl_and_entropy
from ._dual import DUAL_STARTS, ETA_MAX, minimise_dual
from ._regression import ridge_solve, standardise_columns, unstandardise
from .base import Batch

__all__ = [
    "fit_gating_models",
    "gating_dual",
    "gating_dual_hessian",
    "max_entropy_scale",
    "new_rho",
    "unchanged_gating",
    "update_gating",
]

ACTIVE_MULTIPLIER = 1e-6
"""A dual multiplier above this counts as positive in the gating's optimality check."""
MAX_ENTROPY_STEPS = 60
"""Bisection steps of :func:`max_entropy_scale` (t to 2⁻⁶⁰)."""


def _log_or_minus_inf(c: np.ndarray) -> np.ndarray:
    """log c with log 0 = −inf (without a divide warning)."""
    return np.log(c, where=c > 0, out=np.full(c.shape, -np.inf))


def fit_gating_models(
    contexts: np.ndarray,
    rewards: np.ndarray,
    log_density: np.ndarray,
    importance: np.ndarray,
    ridge: float = 1e-6,
    min_ess: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-component gating reward models R_j(x) = ρ̄_jᵀ φ(x) (docs/algorithms.md §3.1).

    Weighted ridge regressions of the standardised rewards on column-standardised φ(x), with weights
    π_j(θ_i|x_i)·c_i normalised per component, mapped back to the raw φ(x) and centred across
    components. A component whose weights have an ESS below ``min_ess`` is *starved* and gets the
    mean of the fitted models (docs/algorithms.md §7).

    Parameters
    ----------
    contexts : array, shape (n, dx)
    rewards, importance : arrays, shape (n,)
        r_i and c_i.
    log_density : array, shape (n, K)
        log π_j(θ_i|x_i) of the updated sub-policies (−inf outside sample i's group).
    ridge, min_ess : float

    Returns
    -------
    rho_bar : array, shape (K, dφ)
    ess : array, shape (K,)
    starved : bool array, shape (K,)
    """
    n = contexts.shape[0]
    phis, mean, scale = standardise_columns(quadratic_features(contexts), np.full(n, 1.0 / n))
    sr = rewards.std()
    rs = (rewards - rewards.mean()) / (sr if sr > 0 else 1.0)
    logw = log_density + _log_or_minus_inf(importance)[:, None]
    w = normalised_exp(logw)
    ess = np.where(np.isfinite(logw.max(axis=0)), effective_sample_size(w, axis=0), 0.0)
    starved = (ess < min_ess) | (ess == 0.0)
    gram = weighted_outer_sums(w, phis, phis)
    beta = ridge_solve(gram, (w * rs[:, None]).T @ phis, ridge)
    rho_bar = unstandardise(beta, mean, scale)
    if np.any(starved):
        rho_bar[starved] = rho_bar[~starved].mean(axis=0) if np.any(~starved) else 0.0
    return rho_bar - rho_bar.mean(axis=0), ess, starved


@njit(cache=True)
def _gating_dual_sums(log_q: np.ndarray, R: np.ndarray, eta: float, omega: float) -> np.ndarray:
    """Σ_i of log Z_i, KL_i, H_i and of the three entries of Cov_πi(log q − log π, −log π), over
    the rows of ``log_q``, ``R`` (n, K), in one pass (π_i = softmax((η log q_i + R_i)/(η + ω)))."""
    n, K = log_q.shape
    tau = eta + omega
    out = np.zeros(6)
    log_pi = np.empty(K)
    pi = np.empty(K)
    for i in range(n):
        top = -np.inf
        for j in range(K):
            log_pi[j] = (eta * log_q[i, j] + R[i, j]) / tau
            top = max(top, log_pi[j])
        total = 0.0
        for j in range(K):
            pi[j] = np.exp(log_pi[j] - top)
            total += pi[j]
        log_z = top + np.log(total)
        kl = entropy = 0.0
        for j in range(K):
            log_pi[j] -= log_z
            pi[j] /= total
            if pi[j] > 0.0:  # a term of probability 0 adds 0 (also where log q = −inf)
                kl += pi[j] * (log_pi[j] - log_q[i, j])
                entropy -= pi[j] * log_pi[j]
        c11 = c12 = c22 = 0.0
        for j in range(K):
            if pi[j] > 0.0:
                a = log_q[i, j] - log_pi[j] + kl  # E_π(log q − log π) = −KL
                b = -log_pi[j] - entropy
                c11 += pi[j] * a * a
                c12 += pi[j] * a * b
                c22 += pi[j] * b * b
        out[0] += log_z
        out[1] += kl
        out[2] += entropy
        out[3] += c11
        out[4] += c12
        out[5] += c22
    return out


def gating_dual_hessian(
    params: np.ndarray, log_q: np.ndarray, R: np.ndarray, epsilon: float, alpha: float
) -> tuple[float, np.ndarray, np.ndarray]:
    r"""Dual of the gating layer, its gradient and its Hessian (docs/algorithms.md §3.2).

    .. math::

        g(η, ω) = εη − αω + (η+ω)\, \mathrm{mean}_i \log \sum_j
        \exp\frac{η \log q(j|x_i) + R_j(x_i)}{η+ω},

    ∂g/∂η = ε − mean_i KL(π(·|x_i)‖q(·|x_i)), ∂g/∂ω = mean_i H(π(·|x_i)) − α, and
    ∇²g = mean_i Cov_π(·|x_i)(y, y) / (η + ω) with y = (log q − log π, −log π), at ``params`` =
    (η, ω), with ``log_q`` (n, K) = log q(j|x_i) of the old gating and ``R`` (n, K) = R_j(x_i).

    Returns
    -------
    g : float
    grad : array, shape (2,)
    hess : array, shape (2, 2)
    """
    eta, omega = float(params[0]), float(params[1])
    tau = eta + omega
    sums = _gating_dual_sums(log_q, R, eta, omega) / log_q.shape[0]
    g = epsilon * eta - alpha * omega + tau * sums[0]
    hess = np.array([[sums[3], sums[4]], [sums[4], sums[5]]]) / tau
    return float(g), np.array([epsilon - sums[1], sums[2] - alpha]), hess


def gating_dual(
    params: np.ndarray, log_q: np.ndarray, R: np.ndarray, epsilon: float, alpha: float
) -> tuple[float, np.ndarray]:
    """The gating dual and its gradient (:func:`gating_dual_hessian` without the Hessian)."""
    return gating_dual_hessian(params, log_q, R, epsilon, alpha)[:2]


# ============================================================================ the step


def unchanged_gating(K: int) -> dict[str, Any]:
    """The gating metrics of an update that leaves the gating as it is (K = 1)."""
    return {
        "gating_eta": 0.0,
        "gating_omega": 0.0,
        "gating_failed": False,
        "gating_ess": np.zeros(K),
        "gating_starved": np.zeros(K, dtype=bool),
    }


def max_entropy_scale(log_q: np.ndarray, epsilon: float) -> float:
    """The smallest t ∈ [0, 1] with mean_i KL(π_t(·|x_i)‖q(·|x_i)) ≤ ε, π_t ∝ q^t, by bisection.

    π_t, the gating ρ′ = tρ, is the gating of highest mean entropy inside the KL ball (the
    maximiser of mean H(π) − η (mean KL(π‖q) − ε) is π ∝ q^{η/(1+η)}); its KL and entropy fall as t
    grows (docs/algorithms.md §3.3). ``log_q`` (n, K) = log q(j|x_i).
    """

    def kl(t: float) -> float:
        return gating_kl_and_entropy(log_softmax(t * log_q, axis=1), log_q)[0]

    if kl(0.0) <= epsilon:
        return 0.0
    lo, hi = 0.0, 1.0  # kl(lo) > ε ≥ kl(hi) = 0
    for _ in range(MAX_ENTROPY_STEPS):
        t = 0.5 * (lo + hi)
        lo, hi = (t, hi) if kl(t) > epsilon else (lo, t)
    return hi


def _kl_and_entropy(phi: np.ndarray, rho: np.ndarray, log_q: np.ndarray) -> tuple[float, float]:
    """mean_i KL(π(·|x_i)‖q(·|x_i)) and mean_i H(π(·|x_i)) of the gating π with parameters ``rho``
    (K, dφ), from φ(x_i) (n, dφ) and ``log_q`` (n, K) = log q(j|x_i) (no candidate policy built,
    the old gating not evaluated again)."""
    return gating_kl_and_entropy(log_softmax(phi @ rho.T, axis=1), log_q)


def _max_entropy_gating(
    rho_old: np.ndarray,
    phi: np.ndarray,
    log_q: np.ndarray,
    epsilon: float,
    alpha: float,
    tol: float,
) -> np.ndarray | None:
    """The highest-entropy gating inside the KL ball if the entropy bound α is out of its reach
    (the gating problem is infeasible), else None."""
    rho = max_entropy_scale(log_q, epsilon) * rho_old
    kl, entropy = _kl_and_entropy(phi, rho, log_q)
    return rho if kl <= epsilon * (1 + tol) and entropy < alpha - tol else None


def new_rho(rho: np.ndarray, rho_bar: np.ndarray, params: np.ndarray) -> np.ndarray:
    """ρ*_j = (η ρ_j + ρ̄_j)/(η + ω), shape (K, dφ) (docs/algorithms.md §3.2)."""
    eta, omega = params
    return (eta * rho + rho_bar) / (eta + omega)


def _solve_gating(
    rho_old: np.ndarray,
    phi: np.ndarray,
    log_q: np.ndarray,
    rho_bar: np.ndarray,
    warm_start: np.ndarray,
    epsilon: float,
    alpha: float,
    tol: float,
) -> np.ndarray | None:
    """The accepted (η, ω) of the gating dual, or None (docs/algorithms.md §3.2); ``phi`` (n, dφ)
    = φ(x_i)."""
    R = phi @ rho_bar.T
    bounds = [(1e-8, ETA_MAX), (0.0, 0.0 if alpha == 0.0 else ETA_MAX)]

    def accept(params: np.ndarray, tight: bool = False) -> bool:
        rho = new_rho(rho_old, rho_bar, params)
        if not np.all(np.isfinite(rho)):
            return False
        kl, entropy = _kl_and_entropy(phi, rho, log_q)
        if not (kl <= epsilon * (1 + tol) and entropy >= alpha - tol):
            return False
        # complementary slackness: a positive multiplier's bound holds with equality
        return not tight or (
            (params[0] <= ACTIVE_MULTIPLIER or kl >= epsilon * (1 - tol))
            and (params[1] <= ACTIVE_MULTIPLIER or entropy <= alpha + tol)
        )

    def dual(p: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        return gating_dual_hessian(p, log_q, R, epsilon, alpha)

    ok = False
    if np.all(np.isfinite(warm_start)):  # warm, but only if it reached the optimum
        params, _, ok = minimise_dual(
            dual, (warm_start.copy(),), bounds, lambda p: accept(p, tight=True), newton=True
        )
    if not ok:
        params, _, ok = minimise_dual(dual, DUAL_STARTS, bounds, accept, newton=True)
    if not ok:  # Newton's points fail the check: L-BFGS-B, as a second opinion
        params, _, ok = minimise_dual(lambda p: dual(p)[:2], DUAL_STARTS, bounds, accept)
    return params if ok else None


def update_gating(
    old: GaussianMixturePolicy,
    batch: Batch,
    log_q: np.ndarray,
    log_density: np.ndarray,
    warm_start: np.ndarray,
    *,
    epsilon: float,
    alpha: float,
    ridge: float,
    tol: float,
    min_ess: float,
) -> tuple[np.ndarray, dict[str, Any], bool]:
    """The gating update with the updated sub-policies (docs/algorithms.md §3).

    ``old`` is the policy q that drew ``batch``, ``log_q`` (n, K) = log q(j|x_i), ``log_density`` (n, K) = log π_j(θ_i|x_i) of the updated
    sub-policies, −inf outside sample i's group (as
    :func:`~ladips.learners.subpolicy.update_subpolicies` returns it); ``warm_start`` (2,) the last accepted (η, ω) (NaN before the
    first), updated in place. The bounds: mean KL ≤ ε and mean entropy ≥ α ∈ [0, ln K], checked to
    ``tol``; ``ridge`` and ``min_ess`` as in :func:`fit_gating_models`.

    Returns
    -------
    rho : array, shape (K, dφ)
        The new gating (the old one if the update failed).
    info : dict
        ``gating_eta``, ``gating_omega`` (0 for the highest-entropy gating), ``gating_failed``,
        ``gating_ess``, ``gating_starved``.
    infeasible : bool
        The entropy bound was out of reach: ``rho`` is the highest-entropy gating in the KL ball.
    """
    K = old.n_components
    info = unchanged_gating(K)
    if K == 1:
        return old.rho, info, False
    x = batch.contexts
    rho_bar, info["gating_ess"], info["gating_starved"] = fit_gating_models(
        x, batch.rewards, log_density, batch.importance, ridge, min_ess
    )
    phi = quadratic_features(old.check_contexts(x))  # as gating_log_probs computes it
    params = _solve_gating(old.rho, phi, log_q, rho_bar, warm_start, epsilon, alpha, tol)
    if params is None:
        rho = _max_entropy_gating(old.rho, phi, log_q, epsilon, alpha, tol)
        info["gating_failed"] = rho is None
        return (old.rho, info, False) if rho is None else (rho, info, True)
    info["gating_eta"], info["gating_omega"] = float(params[0]), float(params[1])
    warm_start[:] = info["gating_eta"], info["gating_omega"]
    return new_rho(old.rho, rho_bar, params), info, False
