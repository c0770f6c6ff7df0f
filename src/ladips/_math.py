"""Small numerical kernels used on hot paths (plain numpy, numba-compiled passes and direct LAPACK
calls: scipy's and numpy's wrappers carry overhead that costs more than the arithmetic for the
(500, 10) arrays and 15 × 15 matrices of an update)."""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.linalg.lapack import dsyevd

__all__ = [
    "effective_sample_size",
    "log_softmax",
    "logsumexp",
    "normalised_exp",
    "responsibility_weights",
    "symmetric_eigh",
    "weighted_outer_sums",
]

FASTMATH_SUMS = {"reassoc", "contract"}
"""numba fastmath flags of the compiled sums over samples (the reward model's moments, the
sub-policies' densities): reordered and fused sums, vectorised over the samples, and no assumptions
about NaN or inf, so that non-finite inputs stay non-finite."""

EINSUM_CHUNK = 8192
"""Rows up to which :func:`weighted_outer_sums` equals einsum bit for bit (einsum's buffer size:
longer arrays are summed in chunks, and then by einsum itself)."""


def symmetric_eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and eigenvectors of a symmetric matrix (d, d) from its lower
    triangle: LAPACK's ``syevd``, as ``numpy.linalg.eigh`` calls it (the same numbers), without
    numpy's wrapper (a third of the time of a 15 × 15 problem)."""
    w, v, info = dsyevd(a, compute_v=1, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"eigenvalues did not converge (syevd info {info})")
    return w, v


def logsumexp(a: np.ndarray, axis: int | None = None, keepdims: bool = False) -> np.ndarray:
    """log Σ exp(a) along ``axis`` (all entries if None), stable for large and −inf entries (a row
    of all −inf gives −inf, +inf gives +inf, NaN gives NaN). Along the last axis of a float array
    (the (n, K) rows of an update) by a compiled pass over the rows: numpy's reductions over a short
    last axis cost ten times the arithmetic."""
    a = np.asarray(a)
    if axis is not None and a.ndim and axis in (-1, a.ndim - 1) and a.dtype == np.float64:
        out = np.empty(a.shape[:-1])
        _logsumexp_rows(np.ascontiguousarray(a).reshape(-1, a.shape[-1]), out.reshape(-1))
        return out[..., None] if keepdims else out
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):  # a slice of only −inf gives −inf
        out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    if keepdims:
        return out
    return np.squeeze(out) if axis is None else np.squeeze(out, axis=axis)


@njit(cache=True, inline="always")
def _row_logsumexp(row: np.ndarray) -> float:
    """log Σ_k exp(row[k]): NaN if the row holds a NaN, its maximum if that is ±inf (only −inf, or
    a +inf), else max + log Σ exp(row − max)."""
    top, nan = -np.inf, False
    for v in row:
        nan |= np.isnan(v)
        top = max(top, v)
    if nan or not np.isfinite(top):
        return np.nan if nan else top
    total = 0.0
    for v in row:
        total += np.exp(v - top)
    return np.log(total) + top


@njit(cache=True)
def _logsumexp_rows(a: np.ndarray, out: np.ndarray) -> None:
    for i in range(a.shape[0]):
        out[i] = _row_logsumexp(a[i])


@njit(cache=True)
def _responsibility_weights_kernel(
    log_joint: np.ndarray, j: int, power: float, scale: np.ndarray, out: np.ndarray
) -> tuple[float, float]:
    top = -np.inf
    for i in range(log_joint.shape[0]):  # out[i] = log q(j|i) = log_joint[i, j] − logsumexp_k
        log_z = _row_logsumexp(log_joint[i])
        # no component has the sample (log Z = −inf; or a NaN): responsibility 0
        out[i] = log_joint[i, j] - log_z if np.isfinite(log_z) else -np.inf
        top = max(top, out[i])
    total = total_sq = 0.0
    for i in range(log_joint.shape[0]):  # exp(p (log q − top)) · scale; 0 where q = 0, any p
        v = out[i]
        out[i] = np.exp(power * (v - top)) * scale[i] if np.isfinite(v) and top > -np.inf else 0.0
        total += out[i]
        total_sq += out[i] * out[i]
    return total, total_sq


def responsibility_weights(
    log_joint: np.ndarray, j: int, power: float, scale: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """Weights q(j|i)^p · s_i, q(j|i) = exp(log_joint[i, j] − logsumexp_k log_joint[i, k]) the
    responsibility, scaled so that the largest q(j|i) counts as 1 (then e^±700 joints are fine),
    and their sum, in one compiled pass over the rows (no (n, K) temporaries).

    Parameters
    ----------
    log_joint : array, shape (n, K)
        Log joint densities log q(j|x_i) + log q(θ_i|x_i, j), entries −inf allowed (a row of only
        −inf, or −inf in column j: weight 0, also for p = 0).
    j : int
    power : float
        p ≥ 0.
    scale : array, shape (n,)
        s_i ≥ 0.

    Returns
    -------
    weights : array, shape (n,)
    total : float
        Their sum (0 if no sample has weight).
    ess : float
        Their effective sample size (Σw)²/Σw² (0 if no sample has weight).
    """
    out = np.empty(log_joint.shape[0])
    scale = np.ascontiguousarray(scale, dtype=float)
    total, total_sq = _responsibility_weights_kernel(log_joint, int(j), float(power), scale, out)
    return out, float(total), float(total * total / total_sq) if total_sq > 0 else 0.0


def log_softmax(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """a − logsumexp(a) along ``axis``."""
    return a - logsumexp(a, axis=axis, keepdims=True)


def effective_sample_size(weights: np.ndarray, axis: int | None = 0) -> np.ndarray | float:
    """Kish's effective sample size (Σw)² / Σw² of non-negative weights along ``axis``.

    0 where all weights are 0. The one ESS of the package: reuse, starvation and HiREPS's options.

    >>> float(effective_sample_size(np.array([1.0, 1.0, 0.0, 2.0])))
    2.6666666666666665
    """
    w = np.asarray(weights, dtype=float)
    total = np.sum(w, axis=axis)
    sq = np.sum(w * w, axis=axis)
    out = np.divide(
        total * total, sq, out=np.zeros_like(np.asarray(total, dtype=float)), where=sq > 0
    )
    return float(out) if np.ndim(out) == 0 else out


def normalised_exp(logw: np.ndarray, axis: int = 0) -> np.ndarray:
    """exp(logw) normalised to sum to one along ``axis``, in log space (weights of e^±700 are fine);
    a slice of only −inf (or with a NaN) becomes uniform. The columns of a 2-D float array by a
    compiled pass over its rows."""
    if axis == 0 and logw.ndim == 2 and logw.dtype == np.float64:
        out = np.empty(logw.shape)
        _normalised_exp_columns(logw, out)
        return out
    top = np.max(logw, axis=axis, keepdims=True)
    w = np.exp(logw - np.where(np.isfinite(top), top, 0.0))
    total = np.sum(w, axis=axis, keepdims=True)
    return np.where(total > 0, w / np.where(total > 0, total, 1.0), 1.0 / logw.shape[axis])


@njit(cache=True)
def _normalised_exp_columns(logw: np.ndarray, out: np.ndarray) -> None:
    """:func:`normalised_exp` along axis 0 of ``logw`` (n, K): per column, exp(logw − max) over its
    sum, 1/n where the sum is not positive (a column of −inf, a NaN)."""
    n, K = logw.shape
    top = np.full(K, -np.inf)
    nan = np.zeros(K, dtype=np.bool_)
    for i in range(n):
        for k in range(K):
            nan[k] |= np.isnan(logw[i, k])
            top[k] = max(top[k], logw[i, k])
    for k in range(K):
        if nan[k] or not np.isfinite(top[k]):
            top[k] = np.nan if nan[k] else 0.0
    total = np.zeros(K)
    for i in range(n):
        for k in range(K):
            out[i, k] = np.exp(logw[i, k] - top[k])
            total[k] += out[i, k]
    for k in range(K):
        good = total[k] > 0
        scale = 1.0 / total[k] if good else 0.0
        for i in range(n):
            out[i, k] = out[i, k] * scale if good else 1.0 / n


@njit(cache=True)
def _outer_sums_kernel(w: np.ndarray, a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    n, K = w.shape
    F, G = a.shape[1], b.shape[1]
    out[:] = 0.0
    for i in range(n):  # each entry summed over i in order, as einsum's reduction does
        for k in range(K):
            wk = w[i, k]
            for f in range(F):
                t = wk * a[i, f]  # (w·a)·b: einsum's order of the three factors
                for g in range(G):
                    out[k, f, g] += t * b[i, g]


def weighted_outer_sums(w: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Σ_i w_ik a_if b_ig, shape (K, F, G): ``np.einsum("nk,nf,ng->kfg", w, a, b)`` bit for bit.

    K weighted Gram matrices (a = b) in one compiled pass over the rows: einsum's three-operand
    loop costs 5 ms for (1000, 8) weights and 10 features, this 0.8 ms. The same sums in the same
    order (0 + x₀ + x₁ + …, each term (w·a)·b), so the same numbers; above ``EINSUM_CHUNK`` rows
    einsum sums in chunks and is called instead.

    Parameters
    ----------
    w : array, shape (n, K)
    a, b : arrays, shapes (n, F) and (n, G)
    """
    if w.shape[0] > EINSUM_CHUNK:
        return np.einsum("nk,nf,ng->kfg", w, a, b)
    out = np.empty((w.shape[1], a.shape[1], b.shape[1]))
    _outer_sums_kernel(
        np.ascontiguousarray(w, dtype=float),
        np.ascontiguousarray(a, dtype=float),
        np.ascontiguousarray(b, dtype=float),
        out,
    )
    return out
