r"""The sub-policy step: one contextual MORE update per component (docs/algorithms.md §2).

For j = 1..K in sequence (:func:`update_subpolicies`), from the samples (x_i, θ_i, r_i) of the old
policy q:

* sample weights w_i = q(j|x_i, θ_i)^p · b_i · c_i (:func:`subpolicy_weights`, §2.1): the
  responsibility with components 1..j−1 already updated (and restricted to the sample's group),
  b_i = 1/|r_i − max r + 0.01 (max r − min r)| (:func:`reward_focus`), c_i the importance weight of
  a reused sample, p the responsibility power;
* a quadratic reward model R_j(x, θ), fitted by weighted ridge regression on standardised
  z = (θ, x), its quadratic part made negative semi-definite and the linear part refitted
  (:func:`fit_quadratic_model`, §2.2);
* the dual g(η, ω) of the KL- and entropy-bounded problem (:func:`subpolicy_dual`, §2.3, evaluated
  without its constant, §2.4), giving A′ = F L and Σ′ = (η + ω) F with F = (ηP − 2Q_θθ)⁻¹.

The dual is solved as the reduced dual in η (ω in closed form, the root of ξ − KL by
:func:`~ladips.learners._dual.increasing_root`) from the component's last η, and, if that result
fails the bounds check, as the two-variable dual by L-BFGS-B from the warm start and then fixed
starts (:func:`solve_subpolicy`, §2.5). Models and duals are in standardised reward units, so the
update is invariant to the reward scale and η, ω are in those units.

A component is *starved* when the ESS of its weights w is below ``min_ess`` (§7): it keeps its
parameters and its warm start. It *fails* when no start gives a result that passes the checks of
§8.1 (E_j KL(π_j‖q_j) ≤ ξ(1+tol), H(π_j) ≥ H(q_j) − h − tol, Σ′ positive definite): it keeps its
parameters.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from scipy.linalg.lapack import dpotrf

from .._math import normalised_exp, responsibility_weights, symmetric_eigh
from ..policy import GaussianMixturePolicy, linear_features
from ..policy.features import triu_pairs, weighted_quadratic_gram
from ..policy.mixture import cholesky_inverse, expected_gaussian_kl, gaussian_log_density
from ._dual import DUAL_STARTS, ETA_MAX, increasing_root, minimise_dual, root_tolerance
from ._regression import ridge_cholesky, ridge_solve, weighted_moments
from .base import Batch, core_metrics

__all__ = [
    "MIN_ESS",
    "NEGLIGIBLE_WEIGHT",
    "QuadraticModel",
    "SubpolicyProblem",
    "context_weights",
    "fit_quadratic_model",
    "reward_focus",
    "solve_subpolicy",
    "subpolicy_dual",
    "subpolicy_dual_hessian",
    "subpolicy_weights",
    "update_subpolicies",
]

_LOG_2PI = np.log(2.0 * np.pi)
NEGLIGIBLE_WEIGHT = 1e-12
"""Normalised sample weights below this are left out of a reward model's fit."""
MIN_ESS = 2.0
"""Default starvation threshold on the ESS of a fit's weights (docs/algorithms.md §7)."""


def context_weights(log_gating: np.ndarray) -> np.ndarray:
    """Weights (n, K) of E_j over the batch's contexts, ∝ q(j|x_i) from ``log_gating`` (n, K),
    normalised per component in log space: columns sum to one, even where q(j|x) underflows."""
    return normalised_exp(log_gating)


def reward_focus(rewards: np.ndarray) -> np.ndarray:
    """b_i = 1/|r_i − max r + 0.01 (max r − min r)|, scaled to max 1 (all ones if max r = min r)."""
    r_max, r_min = rewards.max(), rewards.min()
    if r_max == r_min:
        return np.ones_like(rewards)
    b = 1.0 / np.abs(rewards - r_max + 0.01 * (r_max - r_min))
    return b / b.max()


def subpolicy_weights(
    log_joint: np.ndarray,
    j: int,
    focus: np.ndarray,
    importance: np.ndarray,
    power: float = 1.0,
) -> tuple[np.ndarray, float]:
    """Sample weights w_i = q(j|x_i, θ_i)^p · b_i · c_i of component j (docs/algorithms.md §2.1).

    Parameters
    ----------
    log_joint : array, shape (n, K)
        log q(j|x_i) + log q(θ_i|x_i, j), the components before j already updated (−inf outside
        sample i's group).
    j : int
    focus, importance : arrays, shape (n,)
        b_i (:func:`reward_focus`) and c_i.
    power : float
        p.

    Returns
    -------
    w : array, shape (n,)
        Summing to one (all zeros if no sample has weight).
    ess : float
        The ESS of w, the starvation criterion.
    """
    w, s, ess = responsibility_weights(log_joint, j, power, importance * focus)
    if not s > 0:
        return np.zeros_like(focus), 0.0
    w /= s
    return w, ess


@dataclass(frozen=True)
class QuadraticModel:
    r"""R(x, θ) = θᵀQ_θθθ + 2θᵀQ_θx x + xᵀQ_xx x + r_θᵀθ + r_xᵀx + ϱ, in standardised reward units.

    Attributes
    ----------
    Q : array, shape (dθ + dx, dθ + dx)
        The symmetric, negative semi-definite quadratic block [[Q_θθ, Q_θx], [Q_θxᵀ, Q_xx]].
    linear : array, shape (dθ + dx,)
        (r_θ, r_x).
    const : float
        ϱ.
    """

    Q: np.ndarray
    linear: np.ndarray
    const: float

    def __call__(self, z: np.ndarray) -> np.ndarray:
        """R at z = (θ, x), shape (n, dθ + dx) -> (n,)."""
        return np.sum((z @ self.Q) * z, axis=1) + z @ self.linear + self.const


@functools.lru_cache(maxsize=16)
def _pair_index(d: int) -> tuple[np.ndarray, np.ndarray]:
    """For the pairs (a, b), a ≤ b, of :func:`~ladips.policy.features.triu_pairs`: their index
    a·d + b in a flattened (d, d) matrix, and 2 − δ_ab (the coefficient of z_a z_b in zᵀQz per
    entry Q_ab of a symmetric Q); read-only."""
    a, b = triu_pairs(d)
    flat, weight = a * d + b, np.where(a == b, 1.0, 2.0)
    flat.setflags(write=False)
    weight.setflags(write=False)
    return flat, weight


def fit_quadratic_model(
    z: np.ndarray,
    rewards: np.ndarray,
    w: np.ndarray,
    ridge: float = 1e-6,
    reference: tuple[np.ndarray, float] | None = None,
) -> QuadraticModel:
    """Weighted quadratic reward model with a negative semi-definite quadratic part (docs/algorithms.md §2.2).

    On z and r standardised with the weighted moments: weighted ridge regression on all monomials
    of degree ≤ 2, the positive eigenvalues of Q set to zero, the linear and constant terms refitted
    on r − zᵀQz; mapped back to z (rewards stay standardised). Samples with a weight below
    ``NEGLIGIBLE_WEIGHT`` are left out.

    Parameters
    ----------
    z : array, shape (n, dz)
        z = (θ, x).
    rewards, w : arrays, shape (n,)
        Rewards and weights summing to one.
    ridge : float
        Ridge on standardised features (not on the intercept).
    reference : (array (dz,), float), optional
        The unweighted scales of z and r that the scale floor refers to (default: those of the
        arguments).
    """
    dz = z.shape[1]
    ref_z, ref_r = (z.std(axis=0), rewards.std()) if reference is None else reference
    keep = w > NEGLIGIBLE_WEIGHT
    if not keep.all():  # samples of other components: nothing to add to the Gram matrix
        z, rewards, w = z[keep], rewards[keep], w[keep] / w[keep].sum()
    m, s = weighted_moments(z, w, reference=ref_z)
    mr, sr = weighted_moments(rewards, w, reference=ref_r)
    gram, rhs = weighted_quadratic_gram(z, w, (rewards - mr) / sr, center=m, scale=s)
    chol = ridge_cholesky(gram, ridge)
    beta = ridge_solve(gram, rhs, ridge, chol)
    flat, pair_weight = _pair_index(dz)
    Qs = np.zeros(dz * dz)
    Qs[flat] = beta[1 + dz :]
    Qs = Qs.reshape(dz, dz)
    Qs = 0.5 * (Qs + Qs.T)  # diagonal kept, off-diagonal coefficient halved onto both entries
    lam, V = symmetric_eigh(Qs)
    Qs = (V * np.minimum(lam, 0.0)) @ V.T
    # the linear refit on the residual rs − zsᵀQs zs: its right-hand side Σ w (1, zs)(rs − zsᵀQs zs)
    # from the Gram's moments of degree ≤ 3, Σ w (1, zs) zs_a zs_b, against q_ab = (2 − δ_ab) Qs_ab
    lead = slice(0, 1 + dz)
    q = Qs.ravel()[flat] * pair_weight
    lin_rhs = rhs[lead] - gram[lead, 1 + dz :] @ q
    lin = ridge_solve(gram[lead, lead], lin_rhs, ridge, None if chol is None else chol[lead, lead])
    # back to z: zs = (z − m)/s
    Q = Qs / np.outer(s, s)
    linear = lin[1:] / s - 2.0 * Q @ m
    const = float(lin[0] - lin[1:] @ (m / s) + m @ Q @ m)
    return QuadraticModel(Q=Q, linear=linear, const=const)


_LAST_FACTOR: list[tuple[Any, float, Any]] = [(None, np.nan, None)]
"""(problem, η, factor) of the last :meth:`SubpolicyProblem.factor` (one entry, replaced at once:
a hit needs the same problem object, so a problem built from another's fields never sees its F)."""


_LAST_SPECTRUM: list[tuple[Any, Any]] = [(None, None)]
"""(problem, (μ, c, W)) of the last :meth:`SubpolicyProblem.spectrum` (one entry, as
``_LAST_FACTOR``)."""


@njit(cache=True)
def _omega_star(logdet_f: float, eta: float, beta: float, d: int, floor: float) -> float:
    """ω*(η) of :meth:`SubpolicyProblem.omega_star`: τ = exp((2β − log|F| − d(log 2π + 1))/d),
    ω = max(τ − η, 0, floor)."""
    tau = np.exp((2.0 * beta - logdet_f - d * (_LOG_2PI + 1.0)) / d)
    return max(tau - eta, 0.0, floor)


@njit(cache=True)
def _reduced_slope(
    mu: np.ndarray,
    c: np.ndarray,
    eta: float,
    xi: float,
    beta: float,
    logdet_cov: float,
    floor: float,
) -> tuple[float, float, float]:
    """:meth:`SubpolicyProblem.reduced_slope` from the spectrum (μ, c), compiled: one pass over k."""
    d = mu.shape[0]
    sum_log = tr_pf = f2_sum = f2_c = f3_c = 0.0
    for k in range(d):
        lam = eta - 2.0 * mu[k]
        if not lam > 0.0:
            return np.inf, np.nan, 0.0
        f = 1.0 / lam
        sum_log += np.log(lam)
        tr_pf += f
        f2_sum += f * f
        f2_c += f * f * c[k]
        f3_c += f * f * f * c[k]
    logdet_f = logdet_cov - sum_log
    omega = _omega_star(logdet_f, eta, beta, d, floor)
    tau = eta + omega
    kl = 0.5 * (tau * tr_pf + f2_c - d - d * np.log(tau) - logdet_f + logdet_cov)
    h_ww = d / (2.0 * tau)
    h_ew = h_ww - 0.5 * tr_pf
    h_ee = h_ww - tr_pf + 0.5 * tau * f2_sum + f3_c
    curvature = h_ee - h_ew * h_ew / h_ww if omega > floor else h_ee
    return xi - kl, curvature, omega


@dataclass(frozen=True)
class SubpolicyProblem:
    """The data of one component's dual: old component, reward model, context moments, bounds.

    The model's θ-terms enter through G = 2 Q_θθ A + [2 Q_θx, r_θ], so that L = ΛA + G and the update
    is A′ = A + F G, without the dual's (η, ω)-independent constant (docs/algorithms.md §2.4).
    """

    A: np.ndarray  # (d, p) old mean map
    chol: np.ndarray  # (d, d) Cholesky factor of the old covariance Σ
    P: np.ndarray  # (d, d) old precision Σ⁻¹
    logdet_cov: float  # log|Σ|
    Qtt: np.ndarray  # (d, d)
    G: np.ndarray  # (d, p) = 2 Q_θθ A + [2 Q_θx, r_θ]
    C: np.ndarray  # (p, p) E_j[ψψᵀ]
    xi: float
    beta: float

    @classmethod
    def build(
        cls,
        A: np.ndarray,
        chol: np.ndarray,
        model: QuadraticModel,
        C: np.ndarray,
        xi: float,
        beta: float,
        chol_inv: np.ndarray | None = None,
    ) -> SubpolicyProblem:
        """The problem of the old component N(Aψ, LLᵀ) (``chol`` L, and L⁻¹ if the caller has it)
        under ``model``, with E_j[ψψᵀ] = ``C`` and the bounds ξ and β."""
        d = A.shape[0]
        chol_inv = cholesky_inverse(chol) if chol_inv is None else chol_inv
        Qtt = model.Q[:d, :d]
        Lq = np.concatenate([2.0 * model.Q[:d, d:], model.linear[:d, None]], axis=1)
        return cls(
            A=A,
            chol=chol,
            P=chol_inv.T @ chol_inv,
            logdet_cov=float(2.0 * np.log(np.diag(chol)).sum()),
            Qtt=Qtt,
            G=2.0 * Qtt @ A + Lq,
            C=C,
            xi=xi,
            beta=beta,
        )

    def eta_min(self) -> float:
        """Smallest η for which Λ = ηP − 2Q_θθ is positive definite (with a margin)."""
        # Λ ≻ 0 iff η > 2 max μ, μ the eigenvalues of Q_θθ v = μ P v, i.e. of Lᵀ Q_θθ L (Σ = L Lᵀ)
        mu = self.spectrum()[0].max()
        return max(1e-8, 2.0 * mu * (1.0 + 1e-6) + 1e-10) if mu > 0 else 1e-8

    def spectrum(self) -> tuple[np.ndarray, np.ndarray]:
        """μ (d,), the eigenvalues of Lᵀ Q_θθ L = V diag(μ) Vᵀ (Σ = L Lᵀ), and c (d,) = diag(B C Bᵀ)
        with B = (L V)ᵀ G: then F = Λ⁻¹ = W diag(1/(η − 2μ)) Wᵀ with W = L V for every η, and the
        dual's η-terms are sums over k of powers of 1/(η − 2μ_k) (:meth:`reduced_slope`).
        """
        mu, c, _ = self._eigen()
        return mu, c

    def _eigen(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(μ, c, W) of :meth:`spectrum`; the last result is kept (for this problem object, as
        :meth:`factor`'s)."""
        last = _LAST_SPECTRUM[0]
        if last[0] is self:
            return last[1]
        mu, V = symmetric_eigh(self.chol.T @ self.Qtt @ self.chol)
        W = self.chol @ V
        B = W.T @ self.G
        eigen = mu, np.sum((B @ self.C) * B, axis=1), W
        _LAST_SPECTRUM[0] = (self, eigen)
        return eigen

    def factor(self, eta: float) -> tuple[np.ndarray, float] | None:
        """F = Λ⁻¹ and log|F|, or None if Λ = ηP − 2Q_θθ is not positive definite: from the
        spectrum, F = Y Yᵀ with Y = W diag(1/√(η − 2μ)) and log|F| = log|Σ| − Σ_k log(η − 2μ_k)
        (no factorisation of Λ; F symmetric by construction).

        The last result is kept (for this problem object and this η): the root finder's last step
        and the bounds check at the root ask for the same factor. F is shared: do not modify it.
        """
        last = _LAST_FACTOR[0]
        if last[0] is self and last[1] == eta:
            return last[2]
        mu, _, W = self._eigen()
        lam = eta - 2.0 * mu
        fac = None
        if lam.min() > 0.0:
            Y = W / np.sqrt(lam)
            fac = Y @ Y.T, float(self.logdet_cov - np.log(lam).sum())
        _LAST_FACTOR[0] = (self, eta, fac)
        return fac

    @property
    def omega_floor(self) -> float:
        """The least ω of the reduced dual: 0 (an entropy bonus raises it: ``BonusProblem``)."""
        return 0.0

    def omega_star(self, logdet_F: float, eta: float) -> float:
        """The ω that minimises the dual for this η: H(π_j) = ½ log|2πe (η+ω) F| = β in closed form,
        τ = exp((2β − log|F| − d(log 2π + 1))/d), ω = max(τ − η, 0, :attr:`omega_floor`)."""
        return _omega_star(
            float(logdet_F), float(eta), float(self.beta), self.A.shape[0], self.omega_floor
        )

    def reduced_slope(self, eta: float) -> tuple[float, float, float]:
        """The reduced dual g̃(η) = min_ω g(η, ω): its slope ξ − KL at (η, ω*(η)), its curvature, and
        ω*(η). The slope increases with η (g̃ is convex); +inf where Λ is not positive definite.

        From :meth:`spectrum` in O(d) per η: with f_k = 1/(η − 2μ_k), log|F| = log|Σ| − Σ log(η −
        2μ_k), tr(PF) = Σ f_k, tr(GᵀFG C) = Σ f_k c_k, tr(Dᵀ P D C) = Σ f_k² c_k (D = FG),
        tr(PF PF) = Σ f_k², tr(Dᵀ P F P D C) = Σ f_k³ c_k: the terms of :func:`subpolicy_dual_hessian`
        without a factorisation of Λ. Above the floor of ω, ω*(η) moves with η and the curvature
        is the reduced one; at the floor it is that of ω fixed (∂ω*/∂η = 0).
        """
        mu, c = self.spectrum()
        return _reduced_slope(
            mu, c, float(eta), self.xi, self.beta, self.logdet_cov, self.omega_floor
        )

    def solve(
        self, eta: float, omega: float, factor: tuple[np.ndarray, float] | None = None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """New mean map A′ = A + F G (= F L) and covariance Σ′ = (η + ω) F, or None (``factor``:
        :meth:`factor` at η, if the caller has it)."""
        fac = self.factor(eta) if factor is None else factor
        if fac is None:
            return None
        F = fac[0]
        return self.A + F @ self.G, (eta + omega) * F


def _dual_terms(
    params: np.ndarray,
    pb: SubpolicyProblem,
    factor: tuple[np.ndarray, float] | None,
    value: bool = True,
) -> tuple[float, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray, float, float]] | None:
    """g (NaN unless ``value``), ∇g and the terms (F, PF, PD, τ, tr PF) the Hessian needs; None
    where Λ is not PD."""
    eta, omega = float(params[0]), float(params[1])
    fac = pb.factor(eta) if factor is None else factor
    if fac is None:
        return None
    F, logdet_F = fac
    d = pb.A.shape[0]
    FG = F @ pb.G
    tau = eta + omega
    logdet_new = d * np.log(tau) + logdet_F
    g = np.nan
    if value:
        g = (
            eta * pb.xi
            - omega * pb.beta
            + 0.5 * np.sum((pb.G.T @ FG) * pb.C)
            - 0.5 * eta * (d * _LOG_2PI + pb.logdet_cov)
            + 0.5 * tau * (d * _LOG_2PI + logdet_new)
        )
    PF = pb.P @ F
    PD = pb.P @ FG
    tr_pf = float(np.trace(PF))
    # E_j KL(π_j‖q_j) = ½[τ tr(PF) + tr(Dᵀ P D E[ψψᵀ]) − d + log|Σ| − log|Σ′|], D = FG
    kl = 0.5 * (tau * tr_pf + float(np.sum((FG.T @ PD) * pb.C)) - d + pb.logdet_cov - logdet_new)
    entropy = 0.5 * (logdet_new + d * (_LOG_2PI + 1.0))
    grad = np.array([pb.xi - kl, entropy - pb.beta])
    return float(g), grad, (F, PF, PD, tau, tr_pf)


def subpolicy_dual(
    params: np.ndarray, problem: SubpolicyProblem, factor: tuple[np.ndarray, float] | None = None
) -> tuple[float, np.ndarray]:
    r"""The sub-policy dual and its gradient at ``params`` = (η, ω) (docs/algorithms.md §2.3, §2.4):

    g(η, ω) = ηξ − ωβ + ½ tr(M E_j[ψψᵀ]) − ½ η log|2πΣ| + ½ (η+ω) log|2π(η+ω)F|, M = LᵀFL − η AᵀPA,

    without its (η, ω)-independent constant (with L = ΛA + G: M = GᵀFG + const);
    ∂g/∂η = ξ − E_j KL(π_j‖q_j), ∂g/∂ω = H(π_j) − β. ``g`` is inf where Λ = ηP − 2Q_θθ is not
    positive definite. ``factor``: ``problem.factor(η)``, if the caller has it.
    """
    terms = _dual_terms(params, problem, factor)
    return (np.inf, np.zeros(2)) if terms is None else (terms[0], terms[1])


def subpolicy_dual_hessian(
    params: np.ndarray,
    problem: SubpolicyProblem,
    factor: tuple[np.ndarray, float] | None = None,
    *,
    value: bool = True,
) -> tuple[float, np.ndarray, np.ndarray]:
    """:func:`subpolicy_dual` and its Hessian, shape (2, 2) (docs/algorithms.md §2.5); the dual's
    value is NaN unless ``value`` (the root finder needs only the derivatives)."""
    terms = _dual_terms(params, problem, factor, value)
    if terms is None:
        return np.inf, np.zeros(2), np.eye(2)
    g, grad, (F, PF, PD, tau, tr_pf) = terms
    d = problem.A.shape[0]
    h_ww = d / (2.0 * tau)
    h_ew = h_ww - 0.5 * tr_pf
    h_ee = (
        h_ww
        - tr_pf
        + 0.5 * tau * float(np.sum(PF * PF.T))
        + float(np.sum((PD.T @ F @ PD) * problem.C))
    )
    return g, grad, np.array([[h_ee, h_ew], [h_ew, h_ww]])


# ============================================================================ one component, all


Solution = tuple[tuple[np.ndarray, np.ndarray], tuple[float, float], int]
"""((A′, Σ′), (η, ω), tries) of a solved sub-policy dual."""
_FactoredSolution = tuple[tuple[np.ndarray, np.ndarray, np.ndarray], tuple[float, float], int]
"""((A′, Σ′, L′), (η, ω), tries), L′ the lower Cholesky factor of Σ′ (``np.linalg.cholesky``)."""


def _checked(
    pb: SubpolicyProblem,
    params: np.ndarray,
    tol: float,
    factor: tuple[np.ndarray, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(A′, Σ′, L′) at ``params`` = (η, ω) if they are finite and meet both bounds (to ``tol``),
    else None (docs/algorithms.md §8.1); L′ is the Cholesky factor of Σ′ the check computed."""
    d = pb.A.shape[0]
    finite = math.isfinite(params[0]) and math.isfinite(params[1])
    new = pb.solve(params[0], params[1], factor) if finite else None
    if new is None or not (np.isfinite(new[0]).all() and np.isfinite(new[1]).all()):
        return None
    A_new, cov_new = new[0], 0.5 * (new[1] + new[1].T)
    # np.linalg.cholesky's numbers without its wrapper; potrf does not see a NaN or an inf, hence
    # the finiteness checks above
    chol, info = dpotrf(cov_new, lower=1, clean=1)
    if info != 0:
        return None
    logdet = 2.0 * np.log(np.diag(chol)).sum()
    kl = expected_gaussian_kl(A_new, cov_new, logdet, pb.A, pb.P, pb.logdet_cov, pb.C)
    entropy = 0.5 * (logdet + d * (_LOG_2PI + 1.0))
    ok = kl <= pb.xi * (1 + tol) and entropy >= pb.beta - tol  # False for a NaN
    return (A_new, cov_new, chol) if ok else None


def solve_subpolicy(
    pb: SubpolicyProblem, warm: tuple[float, float] | np.ndarray = (1.0, 1.0), tol: float = 1e-3
) -> Solution | None:
    """Solve one component's dual (docs/algorithms.md §2.5): the reduced dual from ``warm``'s η,
    then the two-variable dual from ``warm`` and the fixed starts.

    Returns ((A′, Σ′), (η, ω), tries), or None if no start passes the bounds check.
    """
    solution = _solve_factored(pb, warm, tol)
    if solution is None:
        return None
    (A_new, cov_new, _), params, tries = solution
    return (A_new, cov_new), params, tries


def _log_kl_slope(pb: SubpolicyProblem, eta: float) -> tuple[float, float]:
    """The reduced slope ξ − KL at η as log ξ − log KL, and its derivative r′/KL: the same root,
    increasing too, and nearly linear in log η where KL falls like a power of η, so that Newton's
    first steps from a warm start land near the root instead of overshooting it (+inf where Λ is
    not positive definite, as the slope; log(ξ/10⁻³⁰⁰) where KL ≤ 0 by round-off)."""
    r, dr = pb.reduced_slope(eta)[:2]
    if not math.isfinite(r):
        return r, dr
    kl = pb.xi - r
    if not kl > 0:
        return math.log(pb.xi / 1e-300), math.nan
    return math.log(pb.xi / kl), dr / kl


def _solve_factored(
    pb: SubpolicyProblem, warm: tuple[float, float] | np.ndarray, tol: float
) -> _FactoredSolution | None:
    """:func:`solve_subpolicy` with Σ′'s Cholesky factor L′ in the solution, as the check had it."""
    eta_lo = pb.eta_min()
    tol_log = math.log1p(root_tolerance(pb.xi) / pb.xi)  # |log(ξ/KL)| ≤ this: |ξ − KL| ≤ tol
    eta = increasing_root(functools.partial(_log_kl_slope, pb), warm[0], eta_lo, ETA_MAX, tol_log)
    fac = pb.factor(eta)  # usually the root finder's last η: the factor kept by factor()
    params = np.array([eta, pb.omega_star(fac[1], eta) if fac is not None else np.nan])
    tries, solution = 1, _checked(pb, params, tol, fac)
    if solution is None:  # then the full two-variable dual from the starting points
        starts = tuple((max(e, eta_lo), o) for e, o in ((warm[0], warm[1]), *DUAL_STARTS))
        found, more, ok = minimise_dual(
            lambda p: subpolicy_dual(p, pb),
            starts,
            [(eta_lo, ETA_MAX), (0.0, ETA_MAX)],
            lambda p: _checked(pb, p, tol) is not None,
        )
        tries += more
        if not ok:
            return None
        assert found is not None  # minimise_dual returns the accepted point
        params, solution = found, _checked(pb, found, tol)
        assert solution is not None
    return solution, (float(params[0]), float(params[1])), tries


def _log_joint(
    old: GaussianMixturePolicy, batch: Batch, log_gating: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """log q(j|x_i) + log q(θ_i|x_i, j) and log q(θ_i|x_i, j), both −inf outside sample i's group,
    and the group mask."""
    mask = old.group_mask(batch.components, batch.n)
    log_density = batch.component_log_probs(old)
    log_joint = log_gating + log_density
    if mask is not None:  # only the sample's group (docs/algorithms.md §1.2)
        log_joint = np.where(mask, log_joint, -np.inf)
        log_density = np.where(mask, log_density, -np.inf)
    # a copy in the memory layout of component_log_probs (a transposed view): the gating's column
    # reductions over it round as they did over mid.component_log_probs (a C copy changed them)
    return log_joint, log_density.copy(order="K"), mask


def update_subpolicies(
    old: GaussianMixturePolicy,
    batch: Batch,
    log_gating: np.ndarray,
    warm_start: np.ndarray,
    *,
    xi: float,
    h: float,
    ridge: float,
    tol: float,
    min_ess: float,
    power: float = 1.0,
) -> tuple[GaussianMixturePolicy, np.ndarray, dict[str, np.ndarray]]:
    """Contextual MORE on each component in sequence (docs/algorithms.md §2).

    ``old`` is the policy q that drew ``batch``, ``log_gating`` (n, K) = log q(j|x_i);
    ``warm_start`` (K, 2) holds each component's last (η, ω) and is updated in place. The bounds:
    E_j KL(π_j‖q_j) ≤ ξ and H(π_j) ≥ H(q_j) − h, checked to ``tol``; ``ridge``, ``min_ess`` and the
    responsibility power p as in :func:`fit_quadratic_model` and :func:`subpolicy_weights`.

    Returns
    -------
    mid : GaussianMixturePolicy
        ``old`` with the new sub-policies (and the old gating); Σ′'s factors are those of the bounds
        check (the same as a fresh factorisation: ``np.linalg.cholesky``).
    log_density : array, shape (n, K)
        log π_j(θ_i|x_i) of ``mid``'s sub-policies, −inf outside sample i's group (the gating step's
        input: equal to ``mid.component_log_probs`` masked).
    info : dict of arrays, shape (K,)
        ``eta``, ``omega``, ``tries`` (0 where not updated), ``ess``, ``starved``, ``failed``.
    """
    K = old.n_components
    x, theta, r, c = batch.contexts, batch.thetas, batch.rewards, batch.importance
    z = np.concatenate([theta, x], axis=1)
    psi = linear_features(x)
    q_context = context_weights(log_gating)
    log_joint, log_density, mask = _log_joint(old, batch, log_gating)
    focus = reward_focus(r)
    reference = (z.std(axis=0), float(r.std()))
    A, cov, chol = old.A.copy(), old.cov.copy(), old.cholesky.copy()
    chol_inv = old.inverse_cholesky.copy()
    info = {k: np.zeros(K) for k in ("eta", "omega", "ess", "tries")} | {
        k: np.zeros(K, dtype=bool) for k in ("failed", "starved")
    }
    entropy_old = old.component_entropy()
    for j in range(K):
        w, ess = subpolicy_weights(log_joint, j, focus, c, power)
        info["ess"][j] = ess
        if ess < min_ess or ess == 0.0:
            info["starved"][j] = True
            continue
        model = fit_quadratic_model(z, r, w, ridge, reference)
        C = (psi * q_context[:, j, None]).T @ psi
        problem = SubpolicyProblem.build(
            A[j], chol[j], model, C, xi, entropy_old[j] - h, chol_inv[j]
        )
        solution = _solve_factored(problem, warm_start[j], tol)
        if solution is None:
            info["failed"][j] = True
            continue
        (A[j], cov[j], chol[j]), (eta, omega), tries = solution
        info["eta"][j], info["omega"][j], info["tries"][j] = eta, omega, tries
        warm_start[j] = eta, omega
        chol_inv[j] = cholesky_inverse(chol[j])
        log_density[:, j] = gaussian_log_density(theta, psi, A[j], cov[j], (chol[j], chol_inv[j]))
        log_joint[:, j] = log_gating[:, j] + log_density[:, j]
        if mask is not None:
            log_joint[~mask[:, j], j] = -np.inf
            log_density[~mask[:, j], j] = -np.inf
    mid = old.replace(A=A, cov=cov, factors=(chol, chol_inv))
    # a component left as it was keeps old's column, unless mid's log|Σ_j| (summed over a C copy
    # of the factor) rounds differently from old's (a policy built from non-C arrays, e.g. a
    # task's initial policy): then mid's own density, as mid.component_log_probs would give it
    stale = np.flatnonzero((info["tries"] == 0) & (mid.logdet_cov != old.logdet_cov))
    if stale.size:
        log_density[:, stale] = mid._component_log_probs(x, theta, stale)
        if mask is not None:
            log_density[:, stale] = np.where(mask[:, stale], log_density[:, stale], -np.inf)
    return mid, log_density, info


def step_metrics(
    old: GaussianMixturePolicy,
    new: GaussianMixturePolicy,
    batch: Batch,
    log_gating: np.ndarray,
    sub: dict[str, Any],
    gating: dict[str, Any],
) -> dict[str, Any]:
    """The metrics of an update by the sub-policy step (``sub``: its info) and a gating step
    (``gating``: its info): the core metrics of ``old`` → ``new``, the KLs weighted by the old
    gating's context weights, then the steps' own keys."""
    sub, gating = dict(sub), dict(gating)
    metrics = core_metrics(
        old,
        new,
        batch,
        starved=sub.pop("starved"),
        failed=sub.pop("failed"),
        ess=sub.pop("ess"),
        gating_failed=gating.pop("gating_failed"),
        kl_weights=context_weights(log_gating),
        log_gating=log_gating,
    )
    return {**metrics, **sub, **gating}
