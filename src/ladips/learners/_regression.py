"""Weighted standardisation and weighted ridge regression shared by the learners.

Conventions: sample weights are normalised to sum to one before a fit, the first feature is the
intercept and is not penalised, and the ridge acts on standardised features, so that its size (≈1e-6)
means the same on every problem.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dpotrf, dpotrs

from .._math import log_softmax, weighted_outer_sums

__all__ = [
    "SCALE_FLOOR",
    "ridge_cholesky",
    "ridge_solve",
    "standardise_columns",
    "unstandardise",
    "weighted_linear_gaussian",
    "weighted_moments",
    "weighted_softmax_regression",
]

SCALE_FLOOR = 1e-6
"""Smallest weighted scale, as a fraction of the unweighted scale of the same column."""


@njit(cache=True)
def _weighted_mean_scale(
    values: np.ndarray, weights: np.ndarray, least: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Σ_i w_i v_i and max(√(Σ_i w_i (v_i − mean)²), least) (1 where that is 0) per column of
    ``values`` (n, d), in two passes over the rows (the columns' sums side by side). A constant
    column's spread is 0 exactly, whatever its weighted mean rounds to."""
    n, d = values.shape
    mean, scale = np.zeros(d), np.zeros(d)
    changes = np.zeros(d)  # Σ_i |v_i − v_0|: 0 for a constant column
    for i in range(n):
        for a in range(d):
            mean[a] += weights[i] * values[i, a]
    for i in range(n):
        for a in range(d):
            t = values[i, a] - mean[a]
            scale[a] += weights[i] * t * t
            changes[a] += abs(values[i, a] - values[0, a])
    for a in range(d):
        spread = 0.0 if changes[a] == 0.0 else np.sqrt(scale[a])
        scale[a] = max(spread, least[a])
        if not scale[a] > 0:
            scale[a] = 1.0
    return mean, scale


def weighted_moments(
    values: np.ndarray,
    weights: np.ndarray,
    floor: float = SCALE_FLOOR,
    reference: np.ndarray | float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean and standard deviation per column of ``values`` (n,) or (n, d), ``weights``
    (n,) non-negative and summing to one: arrays of shape () or (d,).

    The scale is at least ``floor`` times ``reference`` (default: the unweighted standard deviation
    of the column; pass the full batch's when ``values`` is a subset); a constant column gets 1.
    """
    values = np.asarray(values, dtype=float)
    ref = values.std(axis=0) if reference is None else reference
    columns = values.reshape(values.shape[0], -1)
    least = floor * np.asarray(ref, dtype=float).reshape(-1)
    if least.size == 1:
        least = np.full(columns.shape[1], least[0])
    elif least.size != columns.shape[1]:
        raise ValueError(
            f"reference must be a scalar or one scale per column ({columns.shape[1]}), "
            f"got shape {np.shape(ref)}"
        )
    mean, scale = _weighted_mean_scale(columns, np.asarray(weights, dtype=float), least)
    return mean.reshape(values.shape[1:]), scale.reshape(values.shape[1:])


def _with_ridge(gram: np.ndarray, ridge: float) -> np.ndarray:
    """A copy of ``gram`` (..., F, F) with ``ridge`` added to the diagonal but its first (intercept)
    entry; a single matrix keeps its memory order (a Fortran-ordered one then goes to LAPACK without
    a second copy) and gets the ridge through a strided view of its diagonal."""
    F = gram.shape[-1]
    if gram.ndim == 2:
        reg = gram.copy(order="K")  # contiguous, so that ravel is a view
        reg.ravel(order="K")[F + 1 :: F + 1] += ridge
        return reg
    reg = gram.copy()
    diagonal = np.arange(1, F)
    reg[..., diagonal, diagonal] += ridge
    return reg


def ridge_cholesky(gram: np.ndarray, ridge: float) -> np.ndarray | None:
    """The lower Cholesky factor of G + ridge·I′ (I′ the identity without its first, intercept,
    entry), or None if that matrix is not positive definite.

    ``gram`` (F, F): only its lower triangle is read. It is copied in its own memory order, so that
    a Fortran-ordered matrix (as :func:`~ladips.policy.features.weighted_quadratic_gram` returns)
    goes to LAPACK without a second copy; the factor's upper triangle is not cleared. Its leading
    k × k block is the factor of the leading k × k block of G + ridge·I′: a fit on the first k
    features reuses it.
    """
    chol, info = dpotrf(_with_ridge(gram, ridge), lower=1, clean=0, overwrite_a=1)
    return chol if info == 0 else None


def ridge_solve(
    gram: np.ndarray, rhs: np.ndarray, ridge: float, chol: np.ndarray | None = None
) -> np.ndarray:
    """β (..., F) of (G + ridge·I′) β = b, I′ the identity without its first (intercept) entry.

    ``gram`` (..., F, F): weighted Gram matrices Φᵀ diag(w) Φ, stacked for several fits (for a single
    fit only the lower triangle is read); ``rhs`` (..., F) = Φᵀ diag(w) y. For a single fit,
    ``chol`` is :func:`ridge_cholesky` of ``gram``, if the caller has it; where G + ridge·I′ is not
    positive definite, the least-squares solution.
    """
    if gram.ndim == 2:
        chol = ridge_cholesky(gram, ridge) if chol is None else chol
        if chol is not None:
            return dpotrs(chol, rhs, lower=1)[0]
        reg = _with_ridge(gram, ridge)
        full = np.tril(reg) + np.tril(reg, -1).T
        return np.linalg.lstsq(full, rhs, rcond=None)[0]
    reg = _with_ridge(gram, ridge)
    try:
        return np.linalg.solve(reg, rhs[..., None])[..., 0]
    except LinAlgError:  # a singular fit in the stack: least squares for all of them
        return (np.linalg.pinv(reg) @ rhs[..., None])[..., 0]


def standardise_columns(
    features: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Standardise all columns but the first (the intercept) with weighted moments.

    Returns the standardised features and the mean and scale of columns 1:, so that a coefficient
    vector β of the standardised features maps back to the raw ones by :func:`unstandardise`.
    """
    mean, scale = weighted_moments(features[:, 1:], weights)
    return np.concatenate([features[:, :1], (features[:, 1:] - mean) / scale], axis=1), mean, scale


def unstandardise(beta: np.ndarray, mean: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Coefficients (..., F) of standardised features -> coefficients of the raw features."""
    raw = np.empty_like(beta)
    raw[..., 1:] = beta[..., 1:] / scale
    raw[..., 0] = beta[..., 0] - np.sum(raw[..., 1:] * mean, axis=-1)
    return raw


def _softmax_objective(
    B: np.ndarray, X: np.ndarray, T: np.ndarray, s: np.ndarray, ridge: float
) -> tuple[float, np.ndarray]:
    """Weighted soft-target cross-entropy plus ½·ridge·‖B‖², and the softmax probabilities."""
    log_p = log_softmax(X @ B.T, axis=1)
    loss = -float(np.sum(s[:, None] * T * log_p)) + 0.5 * ridge * float(np.sum(B * B))
    return loss, np.exp(log_p)


def _softmax_hessian(P: np.ndarray, X: np.ndarray, s: np.ndarray, ridge: float) -> np.ndarray:
    """The Hessian (K F, K F) of the objective at the probabilities P (n, K)."""
    n, F = X.shape
    K = P.shape[1]
    sPX = ((s[:, None] * P)[:, :, None] * X[:, None, :]).reshape(n, K * F)
    PX = (P[:, :, None] * X[:, None, :]).reshape(n, K * F)
    H = -(sPX.T @ PX).reshape(K, F, K, F)
    blocks = np.arange(K)
    H[blocks, :, blocks, :] += weighted_outer_sums(s[:, None] * P, X, X)
    return H.reshape(K * F, K * F) + ridge * np.eye(K * F)


def _backtrack(
    B: np.ndarray,
    step: np.ndarray,
    loss: float,
    decrement: float,
    X: np.ndarray,
    T: np.ndarray,
    s: np.ndarray,
    ridge: float,
) -> tuple[np.ndarray, float, np.ndarray]:
    """B − t·step with t halved from 1 until the Armijo condition holds (or t < 1e-10), with its
    objective and probabilities."""
    t = 1.0
    while True:
        B_new = B - t * step
        loss_new, P_new = _softmax_objective(B_new, X, T, s, ridge)
        if loss_new <= loss - 1e-4 * t * decrement or t < 1e-10:
            return B_new, loss_new, P_new
        t *= 0.5


def weighted_softmax_regression(
    features: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray,
    ridge: float = 1e-6,
    init: np.ndarray | None = None,
    *,
    max_iter: int = 100,
    tol: float = 1e-14,
) -> np.ndarray:
    r"""Weighted multinomial logistic regression on soft targets, by Newton's method (IRLS).

    Minimises, over B (K, F),

    .. math:: -\sum_i s_i \sum_k t_{ik} \log \operatorname{softmax}_k(B φ_i) + ½\,λ\,‖B‖²

    on features whose columns 1: are standardised with the weighted moments, every coefficient
    (the intercepts too) penalised (docs/algorithms.md §5.3); mapped back to the raw features and
    centred across the K classes. Newton steps with the exact Hessian and a backtracking line
    search, until half the squared Newton decrement is below ``tol``.

    Parameters
    ----------
    features : array, shape (n, F)
        Raw features, the first column the constant 1 (e.g. :func:`ladips.quadratic_features`).
    targets : array, shape (n, K)
        Soft targets, rows summing to one.
    weights : array, shape (n,)
        Non-negative sample weights (normalised to sum to one here).
    ridge : float
        λ on the standardised features.
    init : array, shape (K, F), optional
        Starting coefficients in raw-feature coordinates (e.g. the previous gating); default zeros.
    max_iter, tol : int, float
        Newton steps at most, and the stopping threshold.

    Returns
    -------
    coef : array, shape (K, F)
        Centred across classes: coef.sum(axis=0) == 0.
    """
    s = weights / weights.sum()
    F = features.shape[1]
    K = targets.shape[1]
    X, mean, scale = standardise_columns(features, s)
    B = np.zeros((K, F))
    if init is not None:
        B[:, 1:] = init[:, 1:] * scale
        B[:, 0] = init[:, 0] + init[:, 1:] @ mean
    loss, P = _softmax_objective(B, X, targets, s, ridge)
    for _ in range(max_iter):
        grad = ((P - targets) * s[:, None]).T @ X + ridge * B
        H = _softmax_hessian(P, X, s, ridge)
        step = ridge_solve(H, grad.ravel(), 0.0).reshape(K, F)  # ridge already in H
        decrement = float(grad.ravel() @ step.ravel())
        if not decrement > 2.0 * tol:
            break
        B, loss, P = _backtrack(B, step, loss, decrement, X, targets, s, ridge)
    coef = unstandardise(B, mean, scale)
    return coef - coef.mean(axis=0)


def weighted_linear_gaussian(
    inputs: np.ndarray,
    outputs: np.ndarray,
    weights: np.ndarray,
    ridge: float = 1e-6,
    cov_reg: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray]:
    r"""Weighted maximum-likelihood linear-Gaussian models y ~ N(A (x, 1), Σ), K at once.

    For each column k of ``weights`` (n, K; non-negative, positive sums): the mean map by weighted
    ridge regression of y = ``outputs`` (n, d) on (1, x), x = ``inputs`` (n, dx; dx may be 0)
    standardised by that column's weighted moments (intercept free), and the biased weighted ML
    covariance of the residuals plus ``cov_reg``·tr(Σ)/d·I (docs/algorithms.md §5.3).

    Returns
    -------
    A : array, shape (K, d, dx + 1)
        Mean maps in the policy's layout: μ_k(x) = A_k (x, 1).
    cov : array, shape (K, d, d)
    """
    n, dx = inputs.shape
    d = outputs.shape[1]
    w = (weights / weights.sum(axis=0)).T  # (K, n)
    K = w.shape[0]
    raw = np.concatenate([np.ones((n, 1)), inputs], axis=1)
    X = np.empty((K, n, dx + 1))
    mean = np.empty((K, dx))
    scale = np.empty((K, dx))
    for k in range(K):
        X[k], mean[k], scale[k] = standardise_columns(raw, w[k])
    WX = X * w[:, :, None]
    gram = np.swapaxes(WX, 1, 2) @ X  # (K, F, F)
    rhs = np.swapaxes(np.swapaxes(WX, 1, 2) @ outputs, 1, 2)  # (K, d, F)
    beta = ridge_solve(np.broadcast_to(gram[:, None], (K, d, dx + 1, dx + 1)), rhs, ridge)
    resid = outputs[None] - X @ np.swapaxes(beta, 1, 2)  # (K, n, d)
    cov = np.swapaxes(resid * w[:, :, None], 1, 2) @ resid
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    trace = np.trace(cov, axis1=1, axis2=2)
    cov = cov + (cov_reg * trace / d)[:, None, None] * np.eye(d)
    coef = unstandardise(beta, mean[:, None, :], scale[:, None, :])  # (K, d, 1 + dx)
    A = np.concatenate([coef[..., 1:], coef[..., :1]], axis=2)
    return A, cov
