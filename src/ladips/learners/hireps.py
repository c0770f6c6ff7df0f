r"""HiREPS and C-REPS, the sample-reweighting baselines (docs/algorithms.md §5).

C. Daniel, G. Neumann, J. Peters: "Hierarchical Relative Entropy Policy Search", AISTATS 2012 and
JMLR 17, 2016. C-REPS: A. Kupcsik, M. P. Deisenroth, J. Peters, G. Neumann, AAAI 2013;
M. P. Deisenroth, G. Neumann, J. Peters: "A Survey on Policy Search for Robotics", 2013.

One update (:func:`reweight_and_refit`) from the samples (x_i, θ_i, r_i), i = 1..N, of the old
mixture q, with importance weights c_i (1 without reuse):

1. the responsibilities p̃_io = q(o|x_i, θ_i) (:func:`log_responsibilities`) and the entropy bound
   κ (:func:`entropy_bound`);
2. the dual g(η, x, v) of the reweighting problem (:func:`hireps_dual`, §5.1; x is χ there), with
   standardised rewards and whitened value features φ (:func:`value_features`) matched to their
   c-weighted mean φ̂, minimised by L-BFGS-B (:func:`solve_dual`); the sample weights are
   W_io ∝ c_i p̃_io^{1+x} e^{(A_i − m)/η}, A_i = r_i − vᵀφ_i;
3. the checks on the weights themselves (§5.2): KL ≤ ε(1 + 10⁻⁴), cross-entropy ≤ κ + 10⁻⁴, feature
   matching < 10⁻⁶; otherwise the old policy is kept and ``failed`` reported;
4. the weighted maximum-likelihood refit of gating and options (:func:`refit_policy`, §5.3); an
   option whose weights have an ESS below ``min_ess`` keeps its parameters (*starved*).

The KL bound holds for the sample weights (``weights_kl``), not for the refitted policy (``kl``).
C-REPS (:mod:`ladips.learners.creps`, §5.4) is the same update with the entropy term switched off
(x = 0) on a single Gaussian. η is in standardised reward units.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .._math import effective_sample_size, log_softmax, logsumexp
from ..policy import GaussianMixturePolicy, quadratic_features
from ..policy.mixture import gating_kl_and_entropy
from ._dual import minimise_dual
from ._regression import weighted_linear_gaussian, weighted_moments, weighted_softmax_regression
from .base import Batch, Learner, core_metrics
from .params import POSITIVE, HyperParameters, Range, param

__all__ = [
    "DualProblem",
    "DualSolution",
    "HiREPS",
    "HiREPSParams",
    "default_min_ess",
    "effective_sample_sizes",
    "entropy_bound",
    "hireps_dual",
    "log_responsibilities",
    "refit_policy",
    "reweight_and_refit",
    "solve_dual",
    "value_features",
]

LOG_FLOOR = -1e6
"""Floor of log p̃ (and of log c): a responsibility of exactly 0 must not give −inf."""
ETA_BOUNDS = (1e-8, 1e8)
X_MAX = 1e3
ETA_STARTS = (1.0, 0.1, 10.0, 0.01, 100.0)
KL_TOL = 1e-4  # relative
ENTROPY_TOL = 1e-4  # absolute, nats
MATCH_TOL = 1e-6  # whitened feature units (see value_features)
WHITEN_FLOOR = 1e-12
GATING_RIDGE = 1e-6
MEAN_RIDGE = 1e-6
COV_REG = 1e-6


# ============================================================================ inputs of the dual


def log_responsibilities(
    policy: GaussianMixturePolicy,
    contexts: np.ndarray,
    thetas: np.ndarray,
    components: np.ndarray | None = None,
) -> np.ndarray:
    """log p̃_io = log q(o|x_i, θ_i) of the old mixture, clipped at ``LOG_FLOOR``, shape (n, K).

    With several groups of options, the responsibilities of sample i run over its group
    (``components`` required; options of other groups get ``LOG_FLOOR``).
    """
    joint = policy.joint_log_probs(contexts, thetas, components)
    return np.maximum(log_softmax(joint, axis=1), LOG_FLOOR)


def entropy_bound(log_resp: np.ndarray, kappa: float) -> float:
    """κ = kappa × the unweighted mean over samples of H(p̃(·|x_i, θ_i)), in nats."""
    return float(kappa * gating_kl_and_entropy(log_resp, log_resp)[1])


def value_features(contexts: np.ndarray) -> np.ndarray:
    """Value features φ: the quadratic context features without the constant, standardised with the
    batch's moments and whitened (docs/algorithms.md §5.1, "Inputs"); axes with a variance below
    ``WHITEN_FLOOR`` times the largest are dropped.

    Returns
    -------
    features : array, shape (n, F)
        F ≤ dφ − 1 (0 for dx = 0); mean 0 and identity covariance over the batch.
    """
    phi = quadratic_features(contexts)[:, 1:]
    n = phi.shape[0]
    mean, scale = weighted_moments(phi, np.full(n, 1.0 / n))
    z = (phi - mean) / scale
    if z.shape[1] == 0:
        return z
    lam, U = np.linalg.eigh(z.T @ z / n)
    keep = lam > WHITEN_FLOOR * max(lam.max(), 0.0)
    return (z @ U[:, keep]) / np.sqrt(lam[keep])


@dataclass(frozen=True)
class DualProblem:
    """The data of the HiREPS dual (docs/algorithms.md §5.1).

    Attributes
    ----------
    log_resp, log_c : arrays, shapes (n, K) and (n,)
        log p̃_io and log c_i, floored at ``LOG_FLOOR``.
    rewards, features : arrays, shapes (n,) and (n, F)
        Standardised rewards r_i and value features φ_i (:func:`value_features`).
    feature_mean : array, shape (F,)
        φ̂, the c-weighted mean of φ.
    epsilon, kappa : float
        ε and κ (nats).
    """

    log_resp: np.ndarray
    log_c: np.ndarray
    rewards: np.ndarray
    features: np.ndarray
    feature_mean: np.ndarray
    epsilon: float
    kappa: float

    @classmethod
    def build(
        cls,
        log_resp: np.ndarray,
        contexts: np.ndarray,
        rewards: np.ndarray,
        importance: np.ndarray,
        epsilon: float,
        kappa: float,
    ) -> DualProblem:
        """Standardise rewards (c-weighted moments) and build the value features."""
        c = importance / importance.sum()
        mean, scale = weighted_moments(rewards, c)
        features = value_features(contexts)
        log_c = np.log(importance, out=np.full_like(importance, LOG_FLOOR), where=importance > 0)
        return cls(
            log_resp=log_resp,
            log_c=np.maximum(log_c, LOG_FLOOR),
            rewards=(rewards - mean) / scale,
            features=features,
            feature_mean=c @ features,
            epsilon=float(epsilon),
            kappa=float(kappa),
        )

    @property
    def n(self) -> int:
        return self.rewards.shape[0]


# ============================================================================ dual


def _log_weights(params: np.ndarray, pb: DualProblem) -> tuple[np.ndarray, np.ndarray, float]:
    """log of c_i p̃_io^{1+x} e^{(A_i − m)/η} (n, K), the advantages A (n,) and m."""
    eta, x, v = params[0], params[1], params[2:]
    A = pb.rewards - pb.features @ v
    m = float(A.max())
    log_W = (1.0 + x) * pb.log_resp + ((A - m) / eta + pb.log_c)[:, None]
    return log_W, A, m


def hireps_dual(params: np.ndarray, pb: DualProblem) -> tuple[float, np.ndarray]:
    r"""The HiREPS dual and its gradient at ``params`` = (η, x, v), shape (2 + F,)
    (docs/algorithms.md §5.1):

    g = ηε + ηxκ + vᵀφ̂ + m + η log(Z/N), Z = Σ_io c_i p̃_io^{1+x} e^{(A_i − m)/η};
    with W_io the normalised terms of Z and w_i = Σ_o W_io: ∂g/∂η = ε + xκ + log(Z/N) −
    Σ_i w_i (A_i − m)/η, ∂g/∂x = η (κ + Σ_io W_io log p̃_io), ∂g/∂v = φ̂ − Σ_i w_i φ_i.
    """
    eta, x, v = params[0], params[1], params[2:]
    log_W, A, m = _log_weights(params, pb)
    log_Z = float(logsumexp(log_W))
    W = np.exp(log_W - log_Z)
    w = W.sum(axis=1)
    log_zn = log_Z - np.log(pb.n)
    g = eta * pb.epsilon + eta * x * pb.kappa + v @ pb.feature_mean + m + eta * log_zn
    grad = np.empty_like(params, dtype=float)
    grad[0] = pb.epsilon + x * pb.kappa + log_zn - w @ (A - m) / eta
    grad[1] = eta * (pb.kappa + np.sum(W * pb.log_resp))
    grad[2:] = pb.feature_mean - w @ pb.features
    return float(g), grad


def sample_weights(params: np.ndarray, pb: DualProblem) -> np.ndarray:
    """Normalised sample weights W_io (n, K), summing to one over all i and o."""
    log_W = _log_weights(params, pb)[0]
    return np.exp(log_W - logsumexp(log_W))


@dataclass(frozen=True)
class DualSolution:
    """Minimiser (η, x, v) of the dual, its weights W_io (n, K; summing to one) and their checks
    (docs/algorithms.md §5.2): ``kl`` = Σ_i w_i log(N w_i / c_i), ``cross_entropy`` =
    −Σ_io W_io log p̃_io, ``match_error`` = max |Σ_i w_i φ_i − φ̂|; ``ok`` if all three bounds hold
    and everything is finite; ``tries``: starting points used."""

    eta: float
    x: float
    v: np.ndarray
    weights: np.ndarray
    kl: float
    cross_entropy: float
    match_error: float
    ok: bool
    tries: int


def _check(params: np.ndarray, pb: DualProblem, tries: int) -> DualSolution:
    """Weights at ``params`` and the checks of docs/algorithms.md §5.2."""
    W = sample_weights(params, pb)
    w = W.sum(axis=1)
    log_ratio = np.log(pb.n * w, out=np.zeros_like(w), where=w > 0) - pb.log_c
    kl = float(np.sum(np.where(w > 0, w * log_ratio, 0.0)))
    cross_entropy = float(-np.sum(W * pb.log_resp))
    match = pb.feature_mean - w @ pb.features
    match_error = float(np.abs(match).max()) if match.size else 0.0
    ok = bool(
        np.all(np.isfinite(params))
        and np.all(np.isfinite(W))
        and kl <= pb.epsilon * (1.0 + KL_TOL)
        and cross_entropy <= pb.kappa + ENTROPY_TOL
        and match_error < MATCH_TOL
    )
    return DualSolution(
        eta=float(params[0]),
        x=float(params[1]),
        v=params[2:].copy(),
        weights=W,
        kl=kl,
        cross_entropy=cross_entropy,
        match_error=match_error,
        ok=ok,
        tries=tries,
    )


def solve_dual(pb: DualProblem, x_max: float = X_MAX) -> DualSolution:
    """Minimise :func:`hireps_dual` by L-BFGS-B from ``ETA_STARTS`` until the checks pass, with
    x ∈ [0, ``x_max``] (0 switches the entropy term off, C-REPS).

    Returns the first solution that passes the checks, or else the last one tried (``ok`` False).
    """
    F = pb.features.shape[1]
    bounds = [ETA_BOUNDS, (0.0, x_max)] + [(None, None)] * F
    starts = [np.concatenate([[eta0, 0.0], np.zeros(F)]) for eta0 in ETA_STARTS]

    checked: list[DualSolution] = []  # the checks of the last point tried, kept for the result

    def accept(params: np.ndarray) -> bool:
        checked.append(_check(params, pb, 0))
        return checked[-1].ok

    _, tries, _ = minimise_dual(lambda p: hireps_dual(p, pb), starts, bounds, accept)
    # minimise_dual returns the last point it checked (the accepted one, or else the last tried)
    last = checked[-1] if checked else _check(starts[-1], pb, 0)  # the dual is finite everywhere
    return dataclasses.replace(last, tries=tries)


# ============================================================================ refit


def effective_sample_sizes(weights: np.ndarray) -> np.ndarray:
    """(Σ_i W_io)² / Σ_i W_io² per option, shape (K,) (0 for an option without weight)."""
    return np.asarray(effective_sample_size(weights, axis=0))


def refit_policy(
    old: GaussianMixturePolicy,
    contexts: np.ndarray,
    thetas: np.ndarray,
    weights: np.ndarray,
    min_ess: float,
) -> tuple[GaussianMixturePolicy, np.ndarray, np.ndarray]:
    """Weighted maximum-likelihood fit of the mixture to the weights W_io (docs/algorithms.md §5.3).

    Parameters
    ----------
    old : GaussianMixturePolicy
        Supplies the parameters of starved options and the gating's starting point.
    contexts, thetas : arrays, shapes (n, dx) and (n, dθ)
    weights : array, shape (n, K)
        W_io (any positive scale).
    min_ess : float
        Options with a smaller ESS keep their parameters.

    Returns
    -------
    policy, ess, starved : GaussianMixturePolicy, array (K,), bool array (K,)

    Raises
    ------
    ValueError
        If the fitted parameters do not make a valid policy (e.g. a singular covariance).
    """
    ess = effective_sample_sizes(weights)
    starved = (ess < min_ess) | (ess == 0)  # an option without any weight cannot be fitted
    fit = ~starved
    A, cov = old.A.copy(), old.cov.copy()
    if np.any(fit):
        A[fit], cov[fit] = weighted_linear_gaussian(
            contexts, thetas, weights[:, fit], MEAN_RIDGE, COV_REG
        )
    rho = old.rho
    if old.n_components > 1:
        s = weights.sum(axis=1)
        K = old.n_components
        targets = np.divide(
            weights, s[:, None], out=np.full_like(weights, 1.0 / K), where=s[:, None] > 0
        )
        rho = weighted_softmax_regression(
            quadratic_features(contexts), targets, s, GATING_RIDGE, init=old.rho
        )
    return old.replace(A=A, cov=cov, rho=rho), ess, starved


# ============================================================================ learners


@dataclass(frozen=True)
class HiREPSParams(HyperParameters):
    """Hyper-parameters of :class:`HiREPS` (defaults: the paper's)."""

    epsilon: float = param(0.5, "ε, bound on the KL of the sample reweighting", POSITIVE)
    kappa: float = param(
        0.98,
        "κ ∈ (0, 1], entropy bound as a fraction of the old responsibilities' entropy",
        Range(0.0, 1.0, False, True),
    )
    min_ess: float | None = param(
        None, "starvation threshold of an option's fit weights (default dθ + dx + 1)", Range(0.0)
    )


def reweight_and_refit(
    old: GaussianMixturePolicy,
    batch: Batch,
    log_resp: np.ndarray,
    *,
    epsilon: float,
    kappa: float,
    x_max: float,
    min_ess: float,
) -> tuple[GaussianMixturePolicy, dict[str, Any]]:
    """One REPS update of ``old``, the policy that drew ``batch``: the sample weights of the dual,
    then the weighted ML refit (docs/algorithms.md §5).

    ``log_resp`` (n, K) = log p̃_io (:func:`log_responsibilities`); ``epsilon``, ``kappa`` the
    bounds ε and κ (nats); ``x_max`` the upper bound of x (0 switches the entropy term off, C-REPS);
    ``min_ess`` the starvation threshold of an option's fit weights.

    Returns
    -------
    policy : GaussianMixturePolicy
        The refitted policy (``old`` if the dual or the refit failed).
    metrics : dict
        The core metrics (a failed dual marks every option ``failed``) and ``eta``, ``xi_ratio``,
        ``weights_kl``, ``cross_entropy``, ``kappa``, ``match_error``, ``tries``.
    """
    K = old.n_components
    x, theta = batch.contexts, batch.thetas
    pb = DualProblem.build(log_resp, x, batch.rewards, batch.importance, epsilon, kappa)
    sol = solve_dual(pb, x_max)
    new, ess, starved, failed = old, effective_sample_sizes(sol.weights), None, not sol.ok
    if not failed:
        try:
            new, ess, starved = refit_policy(old, x, theta, sol.weights, min_ess)
        except ValueError:
            new, failed = old, True
    if failed or starved is None:
        starved = np.zeros(K, dtype=bool)
    metrics = core_metrics(
        old, new, batch, starved=starved, failed=np.full(K, failed), ess=ess, gating_failed=failed
    )
    metrics.update(
        eta=sol.eta,
        xi_ratio=sol.x,
        weights_kl=sol.kl,
        cross_entropy=sol.cross_entropy,
        kappa=kappa,
        match_error=sol.match_error,
        tries=sol.tries,
    )
    return new, metrics


def default_min_ess(policy: GaussianMixturePolicy, min_ess: float | None) -> float:
    """``min_ess``, or dθ + dx + 1 (the fewest samples a full-covariance linear-Gaussian fit needs,
    docs/algorithms.md §7) if None."""
    return float(policy.dim_theta + policy.dim_context + 1) if min_ess is None else min_ess


class HiREPS(Learner):
    """Hierarchical REPS on a mixture policy (docs/algorithms.md §5).

    Built like every :class:`~ladips.learners.base.Learner`: ``HiREPS(policy, params=None, *,
    max_samples=0, nonfinite="raise", **overrides)``, the hyper-parameters in :class:`HiREPSParams`
    (defaults, ranges and meaning), single ones overridden by keyword.
    ``tell`` returns the metrics of :func:`reweight_and_refit`.

    >>> import numpy as np, ladips
    >>> task = ladips.tasks.FourOptima()
    >>> learner = ladips.HiREPS(task.initial_policy(4, np.random.default_rng(0)))
    >>> rng = np.random.default_rng(1)
    >>> contexts = task.sample_contexts(200, rng)
    >>> thetas = learner.ask(contexts, rng)
    >>> metrics = learner.tell(contexts, thetas, task.evaluate(contexts, thetas))
    >>> bool(metrics["weights_kl"] <= 0.5 * (1 + 1e-4)), bool(metrics["failed"].any())
    (True, False)
    """

    Params: ClassVar[type[HyperParameters]] = HiREPSParams

    @property
    def params(self) -> HiREPSParams:
        """The hyper-parameters (a frozen ``Params`` object)."""
        return self._params

    def _check_params(self, policy: GaussianMixturePolicy) -> None:
        self._min_ess = default_min_ess(policy, self.params.min_ess)

    @property
    def min_ess(self) -> float:
        """The starvation threshold in force."""
        return self._min_ess

    def update(self, batch: Batch) -> tuple[GaussianMixturePolicy, dict[str, Any]]:
        old = self.policy
        log_resp = log_responsibilities(old, batch.contexts, batch.thetas, batch.components)
        return reweight_and_refit(
            old,
            batch,
            log_resp,
            epsilon=self.params.epsilon,
            kappa=entropy_bound(log_resp, self.params.kappa),
            x_max=X_MAX,
            min_ess=self.min_ess,
        )
