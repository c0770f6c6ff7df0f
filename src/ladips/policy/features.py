"""Feature maps of the policy class (docs/algorithms.md §1.1).

Two maps are used throughout the package:

* ``linear_features`` ψ(x) = (x, 1) — the sub-policies' mean features, μ_j(x) = A_j ψ(x).
* ``quadratic_features`` φ(x) = (1, x, upper triangle of x xᵀ) — the gating features, and (applied to
  z = (θ, x)) the monomials of the sub-policy layer's quadratic reward model.

The upper triangle is taken row by row (``numpy.triu_indices`` order): for x = (a, b) the quadratic part is
(a², ab, b²).
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit

from .._math import FASTMATH_SUMS

__all__ = [
    "linear_features",
    "n_quadratic_features",
    "quadratic_features",
    "triu_pairs",
    "weighted_quadratic_gram",
]


@functools.lru_cache(maxsize=64)
def triu_pairs(d: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (a, b), a ≤ b, of the upper triangle of a d×d matrix in row-major order
    (cached, read-only)."""
    a, b = np.triu_indices(d)
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


def n_quadratic_features(d: int) -> int:
    """Number of quadratic features of a d-dimensional input: 1 + d + d(d+1)/2."""
    return 1 + d + d * (d + 1) // 2


def _as_2d(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (n, d), got shape {x.shape}")
    return x


def quadratic_features(contexts: np.ndarray) -> np.ndarray:
    """Quadratic features φ(x) = (1, x, upper triangle of x xᵀ).

    Parameters
    ----------
    contexts : array, shape (n, d)

    Returns
    -------
    features : array, shape (n, 1 + d + d(d+1)/2)
    """
    x = _as_2d(contexts, "contexts")
    n, d = x.shape
    out = np.empty((n, n_quadratic_features(d)))
    out[:, 0] = 1.0
    out[:, 1 : 1 + d] = x
    col = 1 + d
    for a in range(d):  # row a of the upper triangle: x_a x_b for b = a..d-1
        np.multiply(x[:, a : a + 1], x[:, a:], out=out[:, col : col + d - a])
        col += d - a
    return out


_BLOCK = 128
"""Samples per block of the moment sums: a block's rows (152 × 128 doubles, 156 KB, for d = 16) stay
in the core's 512 KB L2 cache while every row pair runs over them (128 was 15 % faster than 64 and
as fast as 256: docs/design-notes.md)."""


@njit(cache=True, fastmath=FASTMATH_SUMS)
def _block_rows(
    x: np.ndarray,
    center: np.ndarray,
    scale: np.ndarray,
    root_w: np.ndarray,
    lo: int,
    z: np.ndarray,
    rows: np.ndarray,
) -> int:
    """z[:, :m] = (x − center)/scale transposed and rows[:, :m] = [√w z_a for a < d; √w p_k for every
    pair k] of samples lo..lo+m−1, p_k = z_a z_b (k = (a, b) in row-major order); returns m."""
    d = x.shape[1]
    m = min(rows.shape[1], x.shape[0] - lo)
    for i in range(m):  # the block's rows of x, standardised
        for a in range(d):
            z[a, i] = (x[lo + i, a] - center[a]) / scale[a]
    k = d
    for a in range(d):
        za, ra = z[a], rows[a]
        for i in range(m):
            ra[i] = root_w[lo + i] * za[i]
        for b in range(a, d):
            zb, rk = z[b], rows[k]
            for i in range(m):
                rk[i] = ra[i] * zb[i]
            k += 1
    return m


@njit(cache=True, inline="always")
def _add(out: np.ndarray, at: tuple[int, int, int, int], t: int, va: float, vb: float) -> None:
    s0, s1, start0, start1 = at
    out[s0 + t - start0] += va
    if t >= start1:
        out[s1 + t - start1] += vb


@njit(cache=True, fastmath=FASTMATH_SUMS)
def _row_pair(
    u0: np.ndarray,
    u1: np.ndarray,
    p: np.ndarray,
    m: int,
    at: tuple[int, int, int, int],
    out: np.ndarray,
) -> None:
    """With ``at`` = (s0, s1, start0, start1), start1 ≥ start0, over the first m columns:
    out[s0 + t − start0] += u0 · p_t for t ≥ start0 and out[s1 + t − start1] += u1 · p_t for
    t ≥ start1, both rows against four p_t at a time (eight sums in registers)."""
    P = p.shape[0]
    t = at[2]
    while t + 4 <= P:
        p0, p1, p2, p3 = p[t], p[t + 1], p[t + 2], p[t + 3]
        a0 = a1 = a2 = a3 = b0 = b1 = b2 = b3 = 0.0
        for i in range(m):
            x, y = u0[i], u1[i]
            a0 += x * p0[i]
            a1 += x * p1[i]
            a2 += x * p2[i]
            a3 += x * p3[i]
            b0 += y * p0[i]
            b1 += y * p1[i]
            b2 += y * p2[i]
            b3 += y * p3[i]
        _add(out, at, t, a0, b0)
        _add(out, at, t + 1, a1, b1)
        _add(out, at, t + 2, a2, b2)
        _add(out, at, t + 3, a3, b3)
        t += 4
    for last in range(t, P):
        a0 = b0 = 0.0
        for i in range(m):
            a0 += u0[i] * p[last, i]
            b0 += u1[i] * p[last, i]
        _add(out, at, last, a0, b0)


@njit(cache=True, fastmath=FASTMATH_SUMS)
def _moments_kernel(
    x: np.ndarray,
    center: np.ndarray,
    scale: np.ndarray,
    w: np.ndarray,
    y: np.ndarray,
    plan: np.ndarray,
    out: np.ndarray,
    rhs: np.ndarray,
) -> None:
    n, d = x.shape
    root_w = np.sqrt(w)
    z = np.empty((d, _BLOCK))
    rows = np.empty((d + d * (d + 1) // 2, _BLOCK))
    out[:] = 0.0
    rhs[:] = 0.0
    for lo in range(0, n, _BLOCK):
        m = _block_rows(x, center, scale, root_w, lo, z, rows)
        sw, swy = root_w[lo : lo + m], root_w[lo : lo + m] * y[lo : lo + m]
        out[0] += np.sum(sw * sw)
        rhs[0] += np.sum(sw * swy)
        for r in range(rows.shape[0]):  # degrees 1 and 2: Σ √w (√w z_a), Σ √w (√w p_k)
            a = b = 0.0
            for i in range(m):
                a += sw[i] * rows[r, i]
                b += swy[i] * rows[r, i]
            out[1 + r] += a
            rhs[1 + r] += b
        for q in range(plan.shape[0]):  # degrees 3 and 4: (√w z_a)(√w p_t), (√w p_k)(√w p_t)
            r0, r1, s0, s1, start0, start1 = plan[q]
            _row_pair(rows[r0], rows[r1], rows[d:], m, (s0, s1, start0, start1), out)


@functools.lru_cache(maxsize=16)
def _moment_plan(d: int) -> tuple[np.ndarray, np.ndarray, int]:
    """For d variables: the row pairs of :func:`_moments_kernel` (rows [√w z; √w p] of ``_block_rows``,
    each against the pairs p_t from its start on), the index (F, F) of each Gram entry in the moment
    vector, and the vector's length C(d + 4, 4).

    The moment vector holds each monomial of degree ≤ 4 once: 1, z_a, p_k (= z_a z_b, a ≤ b), then
    z_a z_c z_e (a ≤ c ≤ e) as z_a · p_t, t = (c, e), and z_a z_b z_c z_e (a ≤ b ≤ c ≤ e) as
    p_k · p_t, k = (a, b), t = (c, e), each in the order of its first factor.
    """
    pairs = list(zip(*(index.tolist() for index in triu_pairs(d)), strict=True))  # φ's order
    first = {(a, b): k for k, (a, b) in enumerate(pairs)}
    index: dict[tuple[int, ...], int] = {(): 0} | {(a,): 1 + a for a in range(d)}
    index |= {pair: 1 + d + k for k, pair in enumerate(pairs)}
    # a row against the pairs (c, e) with c ≥ its last variable: the monomials in sorted order
    rows: list[tuple[tuple[int, ...], int]] = [((a,), first[a, a]) for a in range(d)]
    rows += [(pair, first[pair[1], pair[1]]) for pair in pairs]
    segments, size = [], len(index)
    for monomial, start in rows:
        segments.append(size)
        for c, e in pairs[start:]:
            index[(*monomial, c, e)] = size
            size += 1
    plan, r = [], 0
    starts = [start for _, start in rows]
    while r < len(rows):  # pair a row with the next if that one starts no earlier
        if r + 1 < len(rows) and starts[r + 1] >= starts[r]:
            plan.append((r, r + 1, segments[r], segments[r + 1], starts[r], starts[r + 1]))
            r += 2
        else:  # a row alone: its second row is itself, from past the last pair (nothing added)
            plan.append((r, r, segments[r], segments[r], starts[r], len(pairs)))
            r += 1
    features = [(), *((a,) for a in range(d)), *pairs]
    gram_index = np.array(
        [[index[tuple(sorted(f + g))] for g in features] for f in features], dtype=np.intp
    )
    return np.array(plan, dtype=np.int64).reshape(-1, 6), gram_index, size


def weighted_quadratic_gram(
    x: np.ndarray,
    weights: np.ndarray,
    y: np.ndarray,
    center: np.ndarray | None = None,
    scale: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Φᵀ diag(w) Φ and Φᵀ diag(w) y of the quadratic features Φ = ``quadratic_features(z)`` of
    z = (x − center)/scale (default: z = x).

    Every Gram entry is a weighted moment Σ_i w_i z_i^α of degree |α| ≤ 4, and most appear several
    times (each of the C(d + 3, 4) fourth moments in up to six entries): the C(d + 4, 4) distinct
    ones are summed once, in a compiled pass over the samples (standardising them on the way), and
    spread to the matrix. For d = 16, n = 500 (a reaching update's reward model) that is 2.4 times
    fewer multiplications than the Gram product of the 500 × 153 features and half its time
    (docs/design-notes.md).

    Parameters
    ----------
    x : array, shape (n, d)
    weights, y : arrays, shape (n,)
    center, scale : arrays, shape (d,), optional
        Subtracted from and dividing the columns of x before the features are formed.

    Returns
    -------
    gram : array, shape (F, F)
        Symmetric (F = 1 + d + d(d+1)/2; Fortran-ordered, for LAPACK).
    rhs : array, shape (F,)
    """
    x = _as_2d(x, "x")
    d = x.shape[1]
    plan, gram_index, size = _moment_plan(d)
    moments, rhs = np.empty(size), np.empty(gram_index.shape[0])
    _moments_kernel(
        np.ascontiguousarray(x),
        np.zeros(d) if center is None else np.ascontiguousarray(center, dtype=float),
        np.ones(d) if scale is None else np.ascontiguousarray(scale, dtype=float),
        np.ascontiguousarray(weights, dtype=float),
        np.ascontiguousarray(y, dtype=float),
        plan,
        moments,
        rhs,
    )
    return moments[gram_index].T, rhs  # symmetric: the transpose of the C array


def linear_features(contexts: np.ndarray) -> np.ndarray:
    """Linear features ψ(x) = (x, 1) of the sub-policies' means.

    Parameters
    ----------
    contexts : array, shape (n, d)

    Returns
    -------
    features : array, shape (n, d + 1)
    """
    x = _as_2d(contexts, "contexts")
    return np.concatenate([x, np.ones((x.shape[0], 1))], axis=1)
