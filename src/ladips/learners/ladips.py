r"""LaDiPS — Layered Direct Policy Search (SPEC §2).

C. End, R. Akrour, J. Peters, G. Neumann: "Layered Direct Policy Search for Learning Hierarchical
Skills", ICRA 2017.

One update learns layer by layer from the samples (x_i, θ_i, r_i) of the old policy q:

1. **Sub-policy layer** — for j = 1..K in sequence, a contextual MORE step (Abdolmaleki et al.,
   NeurIPS 2015; Tangkaratt et al., 2017) on component j:

   * sample weights w_i = q(j|x_i, θ_i)^p · b_i · c_i (:func:`subpolicy_weights`), the responsibility
     computed with components 1..j−1 already updated; b_i = 1/|r_i − max r + 0.01 (max r − min r)|;
     c_i the importance weight of a reused sample; p = ``responsibility_power`` (1 in the paper);
   * a quadratic reward model R_j(x, θ) fitted by weighted ridge regression on standardised z = (θ, x),
     its quadratic part made negative semi-definite and the linear part refitted
     (:func:`fit_quadratic_model`);
   * the dual g(η, ω) of the KL- and entropy-bounded problem minimised with its analytic gradient
     (:func:`subpolicy_dual`), giving A′ = F L and Σ′ = (η + ω) F with F = (ηP − 2Q_θθ)⁻¹.

2. **Gating layer** — per-component reward models R_j(x) = ρ̄_jᵀ φ(x) fitted with weights π_j(θ_i|x_i)
   of the updated sub-policies (:func:`fit_gating_models`), the dual (:func:`gating_dual`), and the
   closed form ρ*_j = (η ρ_j + ρ̄_j)/(η + ω).

Reward units: every model is fitted on standardised rewards and the duals are solved in those units;
both duals are homogeneous in the reward scale, so rewards of any scale give the same update, and the
multipliers η, ω reported in the metrics are in standardised reward units.

Guarantees (SPEC §2.4), checked on the new policy itself after every update: E_j KL(π_j‖q_j) ≤ ξ(1+tol)
and H(π_j) ≥ H(q_j) − h − tol per component, gating KL ≤ ε(1+tol) and gating entropy ≥ α − tol,
covariances positive definite, probabilities finite. A dual that fails (no positive definite Λ, no
finite value, or a violated bound after restarts) keeps the old parameters and is reported in
``sub_failed`` / ``gating_failed``. A component whose weights have an effective sample size below
``min_ess`` (default dθ + dx + 1) is *starved*: it keeps its parameters and is reported in
``sub_starved``, not as a failure. The ESS used for starvation is that of q(j|x, θ)^p · c, the
component's share of the samples; the reward focus b_i is deliberately excluded from it.

Choices where SPEC is silent (documented here):

* The gating reward models use the weights π_j(θ_i|x_i) · c_i (the importance weight corrects reused
  samples towards the current policy, as in the sub-policy layer).
* The context features of the gating regression are standardised column by column with the batch's
  (unweighted) moments; the ridge then acts in standardised units, which also regularises nearly
  collinear contexts.
* The sub-policy dual is evaluated without its (η, ω)-independent constant, through
  G = 2Q_θθA + [2Q_θx, r_θ] and A′ = A + FG (:class:`_SubpolicyProblem`): after 100 entropy-bounded
  updates that constant reaches 1e10 and stalls L-BFGS-B's relative stopping rule far from the optimum.
* Each component's dual starts from that component's (η, ω) of the previous update, then from fixed
  starting points (1, 1), (10, 10), (0.1, 0.1), (100, 100), (0.01, 0.01) until the bounds check passes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from .._math import logsumexp
from .._validation import check_positive
from ..policy import GaussianMixturePolicy, linear_features, quadratic_features
from ..policy.features import triu_pairs
from ..policy.mixture import expected_gaussian_kl, gaussian_log_density
from ._regression import ridge_solve, standardise_columns, unstandardise, weighted_moments
from .base import Batch, Learner

__all__ = [
    "ContextualMORE",
    "LaDiPS",
    "QuadraticModel",
    "fit_gating_models",
    "fit_quadratic_model",
    "gating_dual",
    "subpolicy_dual",
    "subpolicy_weights",
]

_LOG_2PI = np.log(2.0 * np.pi)
_ETA_MAX = 1e8
_STARTS = ((1.0, 1.0), (10.0, 10.0), (0.1, 0.1), (100.0, 100.0), (0.01, 0.01))


# ============================================================================ sub-policy layer


def _context_weights(log_gating: np.ndarray) -> np.ndarray:
    """Weights of E_j over the batch's contexts, ∝ q(j|x_i), normalised per component in log space.

    Parameters
    ----------
    log_gating : array, shape (n, K)

    Returns
    -------
    weights : array, shape (n, K)
        Columns sum to one (even where q(j|x) underflows to 0 everywhere).
    """
    return _normalised_log_weights(log_gating)


def subpolicy_weights(
    log_joint: np.ndarray,
    j: int,
    rewards: np.ndarray,
    importance: np.ndarray,
    power: float = 1.0,
) -> tuple[np.ndarray, float]:
    """Sample weights w_i = q(j|x_i, θ_i)^p · b_i · c_i of component j (SPEC §2.1).

    Parameters
    ----------
    log_joint : array, shape (n, K)
        log q(j|x_i) + log q(θ_i|x_i, j) with the components before j already updated.
    j : int
    rewards : array, shape (n,)
    importance : array, shape (n,)
        c_i.
    power : float
        p, the responsibility power.

    Returns
    -------
    w : array, shape (n,)
        Normalised to sum to one.
    ess : float
        Effective sample size of q(j|x, θ)^p · c (the starvation criterion).
    """
    log_resp = log_joint[:, j] - logsumexp(log_joint, axis=1)
    share = np.exp(power * (log_resp - log_resp.max())) * importance
    total = share.sum()
    ess = float(total**2 / np.sum(share**2)) if total > 0 else 0.0
    r_max, r_min = rewards.max(), rewards.min()
    if r_max > r_min:
        b = 1.0 / np.abs(rewards - r_max + 0.01 * (r_max - r_min))
        b /= b.max()
    else:
        b = np.ones_like(rewards)
    w = share * b
    s = w.sum()
    return (w / s if s > 0 else w), ess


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


def fit_quadratic_model(
    z: np.ndarray, rewards: np.ndarray, w: np.ndarray, ridge: float = 1e-6
) -> QuadraticModel:
    """Weighted quadratic reward model with a negative semi-definite quadratic part (SPEC §2.1).

    z and r are standardised with the weighted moments (scale floored); the model is fitted by weighted
    ridge regression on all monomials of degree ≤ 2 (off-diagonal coefficients halved into Q), the
    positive eigenvalues of the whole standardised Q are set to zero, the linear and constant terms
    are refitted on r − zᵀQz, and the model is mapped back to the original z (rewards stay
    standardised).

    Parameters
    ----------
    z : array, shape (n, dz)
        z = (θ, x).
    rewards : array, shape (n,)
    w : array, shape (n,)
        Weights summing to one.
    ridge : float
        Ridge on standardised features (the intercept is not penalised).
    """
    dz = z.shape[1]
    m, s = weighted_moments(z, w)
    mr, sr = weighted_moments(rewards, w)
    zs = (z - m) / s
    rs = (rewards - mr) / sr
    phi = quadratic_features(zs)
    wphi = phi * w[:, None]
    gram = phi.T @ wphi
    beta = ridge_solve(gram, wphi.T @ rs, ridge)
    a, b = triu_pairs(dz)
    Qs = np.zeros((dz, dz))
    Qs[a, b] = beta[1 + dz :]
    Qs = 0.5 * (Qs + Qs.T)  # diagonal kept, off-diagonal coefficient halved onto both entries
    lam, V = np.linalg.eigh(Qs)
    Qs = (V * np.minimum(lam, 0.0)) @ V.T
    resid = rs - np.sum((zs @ Qs) * zs, axis=1)
    lin = ridge_solve(gram[: 1 + dz, : 1 + dz], wphi[:, : 1 + dz].T @ resid, ridge)
    # back to z: zs = (z − m)/s
    Q = Qs / np.outer(s, s)
    linear = lin[1:] / s - 2.0 * Q @ m
    const = float(lin[0] - lin[1:] @ (m / s) + m @ Q @ m)
    return QuadraticModel(Q=Q, linear=linear, const=const)


@dataclass(frozen=True)
class _SubpolicyProblem:
    """The data of one component's dual: old component, reward model, context moments, bounds.

    The model's θ-terms enter through G = 2 Q_θθ A + [2 Q_θx, r_θ], so that L = ΛA + G and the update
    is A′ = A + F G: written this way the dual carries no (η, ω)-independent constant of the size of
    Q (∝ 1/Σ when the covariance has shrunk), which would stall the optimiser's relative stopping
    rule far from the optimum, and A′ has no cancellation.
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
    ) -> _SubpolicyProblem:
        d = A.shape[0]
        chol_inv = np.linalg.inv(chol)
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
        mu = np.linalg.eigvalsh(self.chol.T @ self.Qtt @ self.chol).max()
        return max(1e-8, 2.0 * mu * (1.0 + 1e-6) + 1e-10) if mu > 0 else 1e-8

    def factor(self, eta: float) -> tuple[np.ndarray, float] | None:
        """F = Λ⁻¹ and log|F|, or None if Λ = ηP − 2Q_θθ is not positive definite."""
        try:
            chol = np.linalg.cholesky(eta * self.P - 2.0 * self.Qtt)
        except np.linalg.LinAlgError:
            return None
        Ci = np.linalg.inv(chol)
        return Ci.T @ Ci, float(2.0 * np.log(np.diag(Ci)).sum())

    def solve(self, eta: float, omega: float) -> tuple[np.ndarray, np.ndarray] | None:
        """New mean map A′ = A + F G (= F L) and covariance Σ′ = (η + ω) F, or None."""
        fac = self.factor(eta)
        if fac is None:
            return None
        F = fac[0]
        return self.A + F @ self.G, (eta + omega) * F


def subpolicy_dual(params: np.ndarray, problem: _SubpolicyProblem) -> tuple[float, np.ndarray]:
    r"""Dual of the sub-policy layer and its gradient (SPEC §2.1).

    .. math::

        g(η, ω) = ηξ − ωβ + ½ tr(M E_j[ψψᵀ]) − ½ η log|2πΣ| + ½ (η+ω) log|2π(η+ω)F|,
        \quad M = LᵀFL − η AᵀPA,

    evaluated up to a constant: with L = ΛA + G, M = GᵀFG + (AᵀG + GᵀA − 2AᵀQ_θθA), and the bracket
    does not depend on (η, ω), so it is left out (see :class:`_SubpolicyProblem`).
    ∂g/∂η = ξ − E_j KL(π_j‖q_j), ∂g/∂ω = H(π_j) − β.

    Parameters
    ----------
    params : array, shape (2,)
        (η, ω).

    Returns
    -------
    g : float
        ``inf`` where Λ = ηP − 2Q_θθ is not positive definite.
    grad : array, shape (2,)
    """
    eta, omega = float(params[0]), float(params[1])
    pb = problem
    fac = pb.factor(eta)
    if fac is None:
        return np.inf, np.zeros(2)
    F, logdet_F = fac
    d = pb.A.shape[0]
    FG = F @ pb.G
    tau = eta + omega
    logdet_new = d * np.log(tau) + logdet_F
    g = (
        eta * pb.xi
        - omega * pb.beta
        + 0.5 * np.sum((pb.G.T @ FG) * pb.C)
        - 0.5 * eta * (d * _LOG_2PI + pb.logdet_cov)
        + 0.5 * tau * (d * _LOG_2PI + logdet_new)
    )
    kl = expected_gaussian_kl(pb.A + FG, tau * F, logdet_new, pb.A, pb.P, pb.logdet_cov, pb.C)
    entropy = 0.5 * (logdet_new + d * (_LOG_2PI + 1.0))
    return float(g), np.array([pb.xi - kl, entropy - pb.beta])


def _minimise_dual(
    fun: Any,
    starts: tuple[tuple[float, float], ...],
    bounds: list[tuple[float, float]],
    accept: Any,
) -> tuple[np.ndarray | None, int]:
    """L-BFGS-B from each start until ``accept(x)`` holds; return the solution and the tries used."""
    for tries, x0 in enumerate(starts, 1):
        x0 = np.clip(np.asarray(x0, dtype=float), [b[0] for b in bounds], [b[1] for b in bounds])
        if not np.isfinite(fun(x0)[0]):
            continue
        res = minimize(
            fun,
            x0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"ftol": 1e-14, "gtol": 1e-10, "maxiter": 1000},
        )
        if np.all(np.isfinite(res.x)) and accept(res.x):
            return res.x, tries
    return None, len(starts)


# ============================================================================ gating layer


def _log_or_minus_inf(c: np.ndarray) -> np.ndarray:
    """log c with log 0 = −inf (without a divide warning)."""
    return np.log(c, where=c > 0, out=np.full(c.shape, -np.inf))


def _normalised_log_weights(logw: np.ndarray) -> np.ndarray:
    """Columns of exp(logw) normalised to sum to one, in log space; an all −inf column is uniform."""
    top = logw.max(axis=0)
    w = np.exp(logw - np.where(np.isfinite(top), top, 0.0))
    total = w.sum(axis=0)
    return np.where(total > 0, w / np.where(total > 0, total, 1.0), 1.0 / logw.shape[0])


def fit_gating_models(
    contexts: np.ndarray,
    rewards: np.ndarray,
    log_density: np.ndarray,
    importance: np.ndarray,
    ridge: float = 1e-6,
) -> np.ndarray:
    """Per-component gating reward models R_j(x) = ρ̄_jᵀ φ(x) (SPEC §2.2).

    Weighted ridge regressions of the standardised rewards (one scale for all components) on
    column-standardised φ(x), with weights π_j(θ_i|x_i)·c_i normalised per component in log space; the
    K weighted Gram matrices are formed in one batched product. The coefficients are mapped back to
    the raw features φ(x) and centred across components.

    Parameters
    ----------
    contexts : array, shape (n, dx)
    rewards : array, shape (n,)
    log_density : array, shape (n, K)
        log π_j(θ_i|x_i) of the updated sub-policies.
    importance : array, shape (n,)
    ridge : float

    Returns
    -------
    rho_bar : array, shape (K, dφ)
    """
    n = contexts.shape[0]
    phis, mean, scale = standardise_columns(quadratic_features(contexts), np.full(n, 1.0 / n))
    sr = rewards.std()
    rs = (rewards - rewards.mean()) / (sr if sr > 0 else 1.0)
    w = _normalised_log_weights(log_density + _log_or_minus_inf(importance)[:, None])
    gram = np.einsum("nk,nf,ng->kfg", w, phis, phis)
    beta = ridge_solve(gram, (w * rs[:, None]).T @ phis, ridge)
    rho_bar = unstandardise(beta, mean, scale)
    return rho_bar - rho_bar.mean(axis=0)


def gating_dual(
    params: np.ndarray, log_q: np.ndarray, R: np.ndarray, epsilon: float, alpha: float
) -> tuple[float, np.ndarray]:
    r"""Dual of the gating layer and its gradient (SPEC §2.2).

    .. math::

        g(η, ω) = εη − αω + (η+ω)\, \mathrm{mean}_i \log \sum_j
        \exp\frac{η \log q(j|x_i) + R_j(x_i)}{η+ω},

    ∂g/∂η = ε − mean_i KL(π(·|x_i)‖q(·|x_i)), ∂g/∂ω = mean_i H(π(·|x_i)) − α.

    Parameters
    ----------
    params : array, shape (2,)
        (η, ω).
    log_q : array, shape (n, K)
        Old gating log probabilities.
    R : array, shape (n, K)
        R_j(x_i).
    """
    eta, omega = float(params[0]), float(params[1])
    tau = eta + omega
    s = (eta * log_q + R) / tau
    Z = logsumexp(s, axis=1, keepdims=True)
    log_pi = s - Z
    pi = np.exp(log_pi)
    g = epsilon * eta - alpha * omega + tau * float(np.mean(Z))
    kl = float(np.mean(np.sum(pi * (log_pi - log_q), axis=1)))
    ent = float(np.mean(-np.sum(pi * log_pi, axis=1)))
    return g, np.array([epsilon - kl, ent - alpha])


# ============================================================================ the learner


class LaDiPS(Learner):
    """Layered Direct Policy Search (End et al., ICRA 2017).

    Parameters
    ----------
    policy : GaussianMixturePolicy
        Initial policy (not modified).
    xi : float
        ξ > 0, bound on the expected KL of each sub-policy update.
    epsilon : float
        ε > 0, bound on the expected KL of the gating update.
    h : float
        h > 0, the entropy of every sub-policy may drop by at most h per update (β = H(q_j) − h).
    alpha : float
        α ∈ [0, ln K], lower bound on the gating's mean entropy; 0 makes the bound inactive.
    responsibility_power : float
        p ≥ 0 in w_i = q(j|x_i, θ_i)^p · b_i · c_i (SPEC §2.1 extension; the paper uses 1).
    max_samples : int
        Sample reuse: up to this many samples per update (SPEC §2.3); 0 keeps none.
    ridge : float
        Ridge of both layers' regressions, on standardised features.
    tol : float
        Tolerance of the bound checks (relative for KL, absolute for entropy).
    min_ess : float, optional
        Starvation threshold; default dθ + dx + 1.
    nonfinite : {"raise", "drop"}
        What ``tell`` does with NaN or infinite rewards.

    Notes
    -----
    ``tell`` returns, per component (arrays of shape (K,)): ``sub_kl``, ``sub_entropy``, ``sub_eta``,
    ``sub_omega``, ``sub_ess``, ``sub_failed``, ``sub_starved``; for the gating: ``gating_kl``,
    ``gating_entropy``, ``gating_eta``, ``gating_omega``, ``gating_failed``; and ``failures`` (number
    of failed duals), ``sub_tries`` (starting points the sub-policy dual needed, per component; 0 if
    skipped), ``n_samples``, ``reuse_ess``, ``dropped``. KL and entropies are those of the
    returned policy against the old one.
    """

    def __init__(
        self,
        policy: GaussianMixturePolicy,
        xi: float = 1.0,
        epsilon: float = 0.5,
        h: float = 2.0,
        alpha: float = 0.0,
        responsibility_power: float = 1.0,
        *,
        max_samples: int = 0,
        ridge: float = 1e-6,
        tol: float = 1e-3,
        min_ess: float | None = None,
        nonfinite: str = "raise",
    ) -> None:
        super().__init__(policy, max_samples=max_samples, nonfinite=nonfinite, min_ess=min_ess)
        self.xi = check_positive(xi, "xi")
        self.epsilon = check_positive(epsilon, "epsilon")
        self.h = check_positive(h, "h")
        alpha = check_positive(alpha, "alpha", allow_zero=True)
        log_k = np.log(policy.n_components)
        if alpha > log_k * (1 + 1e-12):
            raise ValueError(
                f"alpha must be in [0, ln K] = [0, {log_k:.4g}] for K = {policy.n_components}, "
                f"got {alpha:.4g}"
            )
        self.alpha = min(alpha, log_k)
        self.responsibility_power = check_positive(
            responsibility_power, "responsibility_power", allow_zero=True
        )
        self.ridge = check_positive(ridge, "ridge")
        self.tol = check_positive(tol, "tol")
        # the last (η, ω) of each component's dual: the first starting point of its next one
        self._warm_start = np.ones((policy.n_components, 2))

    # ------------------------------------------------------------------ update

    def _update(self, batch: Batch) -> tuple[GaussianMixturePolicy, dict[str, Any]]:
        old = self.policy
        A, cov, sub = self._update_subpolicies(batch)
        mid = old.replace(A=A, cov=cov)
        rho, gating = self._update_gating(batch, mid)
        new = mid.replace(rho=rho)
        q_context = _context_weights(old.gating_log_probs(batch.contexts))
        metrics = {
            **sub,
            "sub_kl": new.component_kl(old, batch.contexts, q_context),
            "sub_entropy": new.component_entropy(),
            **gating,
            "gating_kl": new.gating_kl(old, batch.contexts),
            "gating_entropy": new.gating_entropy(batch.contexts),
        }
        metrics["failures"] = int(metrics["sub_failed"].sum() + metrics["gating_failed"])
        return new, metrics

    def _update_subpolicies(
        self, batch: Batch
    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Contextual MORE on each component in sequence (SPEC §2.1)."""
        old = self.policy
        K = old.n_components
        x, theta, r, c = batch.contexts, batch.thetas, batch.rewards, batch.importance
        z = np.concatenate([theta, x], axis=1)
        psi = linear_features(x)
        log_gating = old.gating_log_probs(x)
        q_context = _context_weights(log_gating)
        log_joint = log_gating + old.component_log_probs(x, theta)
        A, cov, chol = old.A.copy(), old.cov.copy(), old.cholesky
        out = {k: np.zeros(K) for k in ("sub_eta", "sub_omega", "sub_ess", "sub_tries")} | {
            k: np.zeros(K, dtype=bool) for k in ("sub_failed", "sub_starved")
        }
        entropy_old = old.component_entropy()
        for j in range(K):
            w, ess = subpolicy_weights(log_joint, j, r, c, self.responsibility_power)
            out["sub_ess"][j] = ess
            if ess < self.min_ess:
                out["sub_starved"][j] = True
                continue
            model = fit_quadratic_model(z, r, w, self.ridge)
            C = (psi * q_context[:, j, None]).T @ psi
            problem = _SubpolicyProblem.build(
                A[j], chol[j], model, C, self.xi, entropy_old[j] - self.h
            )
            solution = self._solve_subpolicy(problem, self._warm_start[j])
            if solution is None:
                out["sub_failed"][j] = True
                continue
            (A[j], cov[j]), (eta, omega), tries = solution
            out["sub_eta"][j], out["sub_omega"][j], out["sub_tries"][j] = eta, omega, tries
            self._warm_start[j] = eta, omega
            log_joint[:, j] = log_gating[:, j] + gaussian_log_density(theta, psi, A[j], cov[j])
        return A, cov, out

    def _solve_subpolicy(
        self, pb: _SubpolicyProblem, warm: tuple[float, float] | np.ndarray = (1.0, 1.0)
    ) -> Any:
        """Minimise the dual from ``warm``, then the fixed starting points; return
        ((A′, Σ′), (η, ω), tries) or None if every start fails."""
        d = pb.A.shape[0]
        eta_lo = pb.eta_min()
        bounds = [(eta_lo, _ETA_MAX), (0.0, _ETA_MAX)]

        def accept(params: np.ndarray) -> bool:
            new = pb.solve(*params)
            if new is None or not (np.all(np.isfinite(new[0])) and np.all(np.isfinite(new[1]))):
                return False
            A_new, cov_new = new
            try:
                chol = np.linalg.cholesky(0.5 * (cov_new + cov_new.T))
            except np.linalg.LinAlgError:
                return False
            logdet = 2.0 * np.log(np.diag(chol)).sum()
            kl = expected_gaussian_kl(A_new, cov_new, logdet, pb.A, pb.P, pb.logdet_cov, pb.C)
            entropy = 0.5 * (logdet + d * (_LOG_2PI + 1.0))
            return bool(kl <= pb.xi * (1 + self.tol) and entropy >= pb.beta - self.tol)

        starts = tuple((max(e, 2 * eta_lo), o) for e, o in ((warm[0], warm[1]), *_STARTS))
        params, tries = _minimise_dual(lambda p: subpolicy_dual(p, pb), starts, bounds, accept)
        if params is None:
            return None
        A_new, cov_new = pb.solve(*params)
        return (A_new, 0.5 * (cov_new + cov_new.T)), (float(params[0]), float(params[1])), tries

    def _update_gating(
        self, batch: Batch, mid: GaussianMixturePolicy
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Gating update with the updated sub-policies ``mid`` (SPEC §2.2)."""
        old = self.policy
        info: dict[str, Any] = {"gating_eta": 0.0, "gating_omega": 0.0, "gating_failed": False}
        if old.n_components == 1:
            return old.rho, info
        x = batch.contexts
        log_density = mid.component_log_probs(x, batch.thetas)
        rho_bar = fit_gating_models(x, batch.rewards, log_density, batch.importance, self.ridge)
        log_q = old.gating_log_probs(x)
        R = quadratic_features(x) @ rho_bar.T
        fixed_omega = self.alpha == 0.0
        bounds = [(1e-8, _ETA_MAX), (0.0, 0.0 if fixed_omega else _ETA_MAX)]

        def new_rho(params: np.ndarray) -> np.ndarray:
            eta, omega = params
            return (eta * old.rho + rho_bar) / (eta + omega)

        def accept(params: np.ndarray) -> bool:
            rho = new_rho(params)
            if not np.all(np.isfinite(rho)):
                return False
            cand = mid.replace(rho=rho)
            return bool(
                cand.gating_kl(old, x) <= self.epsilon * (1 + self.tol)
                and cand.gating_entropy(x) >= self.alpha - self.tol
            )

        params, _ = _minimise_dual(
            lambda p: gating_dual(p, log_q, R, self.epsilon, self.alpha), _STARTS, bounds, accept
        )
        if params is None:
            info["gating_failed"] = True
            return old.rho, info
        info["gating_eta"], info["gating_omega"] = float(params[0]), float(params[1])
        return new_rho(params), info


class ContextualMORE(LaDiPS):
    """Contextual MORE (Abdolmaleki et al., NeurIPS 2015; Tangkaratt et al., 2017): LaDiPS with K = 1.

    Parameters
    ----------
    policy : GaussianMixturePolicy
        A single-component policy.
    xi, h : float
        KL bound and entropy drop per update.
    **kwargs
        Further LaDiPS options (``max_samples``, ``ridge``, ``tol``, ``min_ess``, ``nonfinite``).
    """

    def __init__(
        self, policy: GaussianMixturePolicy, xi: float = 1.0, h: float = 2.0, **kwargs: Any
    ) -> None:
        for name in ("epsilon", "alpha", "responsibility_power"):
            if name in kwargs:
                raise ValueError(f"{name} does not apply to ContextualMORE (K = 1, no gating)")
        if isinstance(policy, GaussianMixturePolicy) and policy.n_components != 1:
            raise ValueError(
                f"policy must have K = 1 component for ContextualMORE, got {policy.n_components}"
            )
        super().__init__(policy, xi=xi, epsilon=1.0, h=h, alpha=0.0, **kwargs)
