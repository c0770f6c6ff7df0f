r"""The contextual Gaussian mixture policy of LaDiPS and HiREPS (docs/algorithms.md §1).

.. math::

    \pi(\theta|x) = \sum_j \pi(j|x)\, \mathcal N(\theta \mid A_j \psi(x), \Sigma_j), \qquad
    \pi(j|x) = \operatorname{softmax}_j(\rho_j^\top \phi(x)),

with ψ(x) = (x, 1) and φ(x) = (1, x, upper triangle of x xᵀ) (:mod:`ladips.policy.features`).

The mixture is stored as stacked arrays — ``A`` (K, dθ, dx+1), ``cov`` (K, dθ, dθ), ``rho`` (K, dφ) — so
that sampling, densities and responsibilities of n samples are single vectorised operations. All
densities are computed in log space from Cholesky factors (log-sum-exp for mixtures and
responsibilities); no determinant is ever formed. A policy is immutable: its arrays are read-only
copies, and every update creates a new object.

**Groups** (docs/algorithms.md §1): an optional integer label per component. Components of one group
share what a rollout means — in table tennis a component's group is its stroke (forehand or
backhand DMP weights), so the same θ gives a different outcome in another group. A sample is then
the triple (x, j, θ) observed through its group g = groups[j]: its density is
Σ_{k: groups[k] = g} π(k|x) N(θ|μ_k(x), Σ_k) and its responsibilities run over g's components only
(``components=`` of :meth:`log_prob`, :meth:`joint_log_probs`, :meth:`responsibilities`). With one
group (the default) this is the plain mixture.
"""

from __future__ import annotations

import io
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numba import njit
from scipy.linalg.lapack import dtrtrs

from .._io import atomic_write_bytes, npz_bytes
from .._math import FASTMATH_SUMS, log_softmax, logsumexp, weighted_outer_sums
from .._validation import check_array, check_rng
from ._densities import ACTIVE_THRESHOLD, MixtureDensities, draw_components
from .features import linear_features, n_quadratic_features, quadratic_features

__all__ = [
    "ACTIVE_THRESHOLD",
    "GaussianMixturePolicy",
    "cholesky_inverse",
    "expected_gaussian_kl",
    "gating_kl_and_entropy",
    "gaussian_log_density",
    "log_probs_of",
]

_FORMAT = "ladips.GaussianMixturePolicy/2"
_FORMATS_READ = ("ladips.GaussianMixturePolicy/1", _FORMAT)  # /1: saved before groups existed

_LOG_2PI = np.log(2.0 * np.pi)


def expected_gaussian_kl(
    A_p: np.ndarray,
    cov_p: np.ndarray,
    logdet_p: np.ndarray | float,
    A_q: np.ndarray,
    prec_q: np.ndarray,
    logdet_q: np.ndarray | float,
    psi_moment: np.ndarray,
) -> np.ndarray:
    r"""E_x KL(N(A_p ψ, Σ_p) ‖ N(A_q ψ, Σ_q)) of linear-Gaussian policies from the moment E[ψψᵀ].

    .. math:: ½ [tr(Σ_q⁻¹Σ_p) + tr(DᵀΣ_q⁻¹D\,E[ψψᵀ]) − d + \log|Σ_q| − \log|Σ_p|],\quad D = A_p − A_q

    All arguments may carry the same leading (stacking) dimensions.

    Parameters
    ----------
    A_p, A_q : array, shape (..., d, p)
    cov_p : array, shape (..., d, d)
    logdet_p, logdet_q : float or array, shape (...)
        log|Σ_p|, log|Σ_q|.
    prec_q : array, shape (..., d, d)
        Σ_q⁻¹.
    psi_moment : array, shape (..., p, p)
        E[ψψᵀ] under the context distribution of the expectation.
    """
    D = A_p - A_q
    d = A_p.shape[-2]
    trace = np.sum(prec_q * cov_p, axis=(-2, -1))
    maha = np.sum((prec_q @ D) * (D @ psi_moment), axis=(-2, -1))
    return 0.5 * (trace + maha - d + logdet_q - logdet_p)


_DENSITY_BLOCK = 128
"""Samples per block of :func:`_log_density_kernel`: a block's residuals (dθ × 128 doubles) stay in
the L1 cache while the whitening sums run over them."""


@njit(cache=True, fastmath=FASTMATH_SUMS)
def _log_density_kernel(
    thetaT: np.ndarray,
    psiT: np.ndarray,
    A: np.ndarray,
    chol_inv: np.ndarray,
    logdet: np.ndarray,
    out: np.ndarray,
) -> None:
    """out[k, i] = log N(θ_i | A_k ψ_i, Σ_k) from θᵀ (d, n), ψᵀ (p, n), A (k, d, p), L⁻¹ (k, d, d)
    lower triangular and log|Σ_k| (k,): e = θ − A_k ψ, u = L_k⁻¹ e, −½(uᵀu + log|Σ_k| + d log 2π),
    over blocks of samples (each sample's arithmetic the same in every block and stack)."""
    d, n = thetaT.shape
    p = psiT.shape[0]
    const = d * _LOG_2PI
    diff = np.empty((d, _DENSITY_BLOCK))
    white = np.empty(_DENSITY_BLOCK)
    maha = np.empty(_DENSITY_BLOCK)
    for lo in range(0, n, _DENSITY_BLOCK):
        m = min(_DENSITY_BLOCK, n - lo)
        for k in range(A.shape[0]):
            for a in range(d):  # e_a = θ_a − Σ_q A_aq ψ_q (1-D rows: the loops vectorise)
                e_a, theta_a = diff[a], thetaT[a, lo : lo + m]
                for i in range(m):
                    e_a[i] = theta_a[i]
                for q in range(p):
                    c, psi_q = A[k, a, q], psiT[q, lo : lo + m]
                    for i in range(m):
                        e_a[i] -= c * psi_q[i]
            for i in range(m):
                maha[i] = 0.0
            for a in range(d):  # u_a = Σ_{b ≤ a} (L⁻¹)_ab e_b, uᵀu summed
                c, e_b = chol_inv[k, a, 0], diff[0]
                for i in range(m):
                    white[i] = c * e_b[i]
                for b in range(1, a + 1):
                    c, e_b = chol_inv[k, a, b], diff[b]
                    for i in range(m):
                        white[i] += c * e_b[i]
                for i in range(m):
                    maha[i] += white[i] * white[i]
            for i in range(m):
                out[k, lo + i] = -0.5 * (maha[i] + logdet[k] + const)


def _log_density(
    thetas: np.ndarray,
    psi: np.ndarray,
    A: np.ndarray,
    chol_inv: np.ndarray,
    logdet: np.ndarray,
) -> np.ndarray:
    """log N(θ_i | A_k ψ_i, Σ_k) for stacked components, shape (n, k) (a transposed C array), from
    L_k⁻¹ (k, d, d) and log|Σ_k| (k,); compiled (:func:`_log_density_kernel`)."""
    out = np.empty((A.shape[0], thetas.shape[0]))
    _log_density_kernel(
        np.ascontiguousarray(thetas.T, dtype=float),
        np.ascontiguousarray(psi.T, dtype=float),
        np.ascontiguousarray(A, dtype=float),
        np.ascontiguousarray(chol_inv, dtype=float),
        np.ascontiguousarray(logdet, dtype=float),
        out,
    )
    return out.T


def gating_kl_and_entropy(log_p: np.ndarray, log_q: np.ndarray) -> tuple[float, float]:
    """mean_i KL(p(·|x_i)‖q(·|x_i)) and mean_i H(p(·|x_i)) of two gatings from their log
    probabilities (n, K) on the same contexts (:meth:`GaussianMixturePolicy.gating_kl` and
    :meth:`~GaussianMixturePolicy.gating_entropy` compute them so), in one compiled pass."""
    kl, entropy = _gating_kl_entropy_sums(
        np.asarray(log_p, dtype=float), np.asarray(log_q, dtype=float)
    )
    return kl / log_p.shape[0], entropy / log_p.shape[0]


@njit(cache=True)
def _gating_kl_entropy_sums(log_p: np.ndarray, log_q: np.ndarray) -> tuple[float, float]:
    """Σ_i Σ_k p_ik (log p_ik − log q_ik) and −Σ_i Σ_k p_ik log p_ik, p = exp(log p), each row's
    terms summed in order (a p of 0 against log q = −inf gives NaN, as in numpy)."""
    kl = entropy = 0.0
    for i in range(log_p.shape[0]):
        row_kl = row_h = 0.0
        for k in range(log_p.shape[1]):
            p = np.exp(log_p[i, k])
            row_kl += p * (log_p[i, k] - log_q[i, k])
            row_h -= p * log_p[i, k]
        kl += row_kl
        entropy += row_h
    return kl, entropy


def cholesky_inverse(chol: np.ndarray) -> np.ndarray:
    """L⁻¹ of a lower triangular Cholesky factor L (finite), shape (d, d).

    ``scipy.linalg.solve_triangular(L, I, lower=True)`` without its wrappers (validation, array-API
    dispatch: 0.3 ms of a 15 × 15 solve under load): the same LAPACK call (``trtrs``, on Lᵀ
    transposed when L is C-ordered, as scipy does), the same numbers.
    """
    eye = np.eye(chol.shape[0])
    if chol.flags.f_contiguous:
        inv, info = dtrtrs(chol, eye, lower=1, trans=0)
    else:
        inv, info = dtrtrs(chol.T, eye, lower=0, trans=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular Cholesky factor (trtrs info {info})")
    return inv


def gaussian_log_density(
    thetas: np.ndarray,
    psi: np.ndarray,
    A: np.ndarray,
    cov: np.ndarray,
    factors: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """log N(θ_i | A ψ_i, Σ) of one linear-Gaussian component.

    Parameters
    ----------
    thetas : array, shape (n, d)
    psi : array, shape (n, p)
        Linear features ψ(x_i).
    A : array, shape (d, p)
    cov : array, shape (d, d)
        Positive definite.
    factors : (array (d, d), array (d, d)), optional
        Σ's lower Cholesky factor L and L⁻¹ (:func:`cholesky_inverse`), if the caller has them.

    Returns
    -------
    log_density : array, shape (n,)
    """
    if factors is None:
        chol = np.linalg.cholesky(cov)
        chol_inv = cholesky_inverse(chol)
    else:
        chol, chol_inv = factors
    logdet = 2.0 * np.log(np.diag(chol)).sum()
    return _log_density(thetas, psi, A[None], chol_inv[None], np.array([logdet]))[:, 0]


def _check_groups(groups: object, K: int) -> np.ndarray:
    """Validated int copy of ``groups`` (K,); all zeros when None."""
    if groups is None:
        return np.zeros(K, dtype=np.intp)
    arr = np.array(groups)
    if arr.shape != (K,):
        raise ValueError(f"groups must have shape ({K},), one label per component, got {arr.shape}")
    if arr.dtype.kind not in "iub" and not (
        arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr))
    ):
        raise ValueError(f"groups must be integers, got {arr.dtype} values {arr.tolist()}")
    return arr.astype(np.intp)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class GaussianMixturePolicy(MixtureDensities):
    """Contextual mixture of K linear-Gaussian sub-policies with a softmax gating.

    Parameters
    ----------
    A : array, shape (K, dθ, dx + 1)
        Mean maps: μ_j(x) = A_j (x, 1). A context-free policy has dx = 0 (A: (K, dθ, 1)).
    cov : array, shape (K, dθ, dθ)
        Symmetric positive definite covariances Σ_j.
    rho : array, shape (K, dφ), optional
        Gating parameters over the quadratic features φ(x), dφ = 1 + dx + dx(dx+1)/2.
        Default: zeros (uniform gating).
    groups : int array, shape (K,), optional
        Group label of each component (default: all 0, one group). See the module docstring.

    Raises
    ------
    ValueError
        If a shape does not fit, an entry is not finite, or a covariance is not symmetric positive
        definite.

    Examples
    --------
    >>> import numpy as np
    >>> policy = GaussianMixturePolicy.from_means(np.zeros((2, 3)), np.eye(3), dim_context=1)
    >>> thetas, components = policy.sample(np.zeros((4, 1)), np.random.default_rng(0))
    >>> thetas.shape, components.shape
    ((4, 3), (4,))
    >>> bool(np.allclose(policy.gating_probs(np.zeros((4, 1))).sum(axis=1), 1.0))
    True
    """

    def __init__(
        self,
        A: np.ndarray,
        cov: np.ndarray,
        rho: np.ndarray | None = None,
        groups: np.ndarray | None = None,
    ) -> None:
        A = check_array(A, "A")
        if A.ndim != 3 or A.shape[0] < 1 or A.shape[1] < 1 or A.shape[2] < 1:
            raise ValueError(f"A must have shape (K, dθ, dx + 1) with K, dθ ≥ 1, got {A.shape}")
        K, d, p = A.shape
        cov = check_array(cov, "cov", (K, d, d))
        asym = np.abs(cov - np.swapaxes(cov, 1, 2)).max(axis=(1, 2))
        scale = np.abs(cov).max(axis=(1, 2))
        if np.any(asym > 1e-10 * scale):
            j = int(np.argmax(asym / np.where(scale > 0, scale, 1.0)))
            raise ValueError(
                f"cov must be symmetric: cov[{j}] has an asymmetry of {asym[j]:.3g} "
                f"relative to entries of size {scale[j]:.3g}"
            )
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        dphi = n_quadratic_features(p - 1)
        rho = np.zeros((K, dphi)) if rho is None else check_array(rho, "rho", (K, dphi))
        groups = _check_groups(groups, K)
        chol = np.empty_like(cov)
        for j in range(K):
            try:
                chol[j] = np.linalg.cholesky(cov[j])
            except np.linalg.LinAlgError:
                raise ValueError(f"cov[{j}] is not positive definite") from None
        diag = np.diagonal(chol, axis1=1, axis2=2)
        if not np.all(diag > 0):  # pragma: no cover - cholesky guarantees it on finite input
            raise ValueError("cov is not positive definite")
        chol_inv = np.stack([cholesky_inverse(c) for c in chol])
        self._A = _readonly(A)
        self._cov = _readonly(cov)
        self._rho = _readonly(rho)
        self._chol = _readonly(chol)
        self._chol_inv = _readonly(chol_inv)
        self._logdet = _readonly(2.0 * np.log(diag).sum(axis=1))
        self._groups = _readonly(groups)

    def __setstate__(self, state: dict[str, object]) -> None:
        # unpickled arrays are writable; a policy's are read-only (and shared by ``replace``)
        self.__dict__.update(state)
        for value in self.__dict__.values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_means(
        cls,
        means: np.ndarray,
        cov: np.ndarray,
        gating: np.ndarray | None = None,
        *,
        dim_context: int = 0,
        groups: np.ndarray | None = None,
    ) -> GaussianMixturePolicy:
        """Policy whose sub-policies do not (yet) depend on the context.

        Parameters
        ----------
        means : array, shape (K, dθ)
            Constant means μ_j.
        cov : array, shape (dθ, dθ) or (K, dθ, dθ)
            One covariance for all components, or one each.
        gating : array, shape (K,), optional
            Constant gating probabilities (positive, summing to one); default uniform.
        dim_context : int
            Context dimension dx.
        groups : int array, shape (K,), optional
            Group label of each component (default one group).
        """
        means = check_array(means, "means")
        if means.ndim != 2:
            raise ValueError(f"means must have shape (K, dθ), got {means.shape}")
        K, d = means.shape
        if int(dim_context) != dim_context or dim_context < 0:
            raise ValueError(f"dim_context must be an integer ≥ 0, got {dim_context!r}")
        cov = check_array(cov, "cov")
        if cov.shape == (d, d):
            cov = np.broadcast_to(cov, (K, d, d))
        A = np.zeros((K, d, dim_context + 1))
        A[:, :, -1] = means
        rho = np.zeros((K, n_quadratic_features(dim_context)))
        if gating is not None:
            gating = check_array(gating, "gating", (K,))
            if np.any(gating <= 0) or abs(gating.sum() - 1.0) > 1e-9:
                raise ValueError("gating must be positive and sum to one")
            rho[:, 0] = np.log(gating) - np.log(gating).mean()
        return cls(A=A, cov=cov, rho=rho, groups=groups)

    def replace(
        self,
        A: np.ndarray | None = None,
        cov: np.ndarray | None = None,
        rho: np.ndarray | None = None,
        *,
        factors: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> GaussianMixturePolicy:
        """New policy with some arrays replaced (this one is unchanged).

        Replacing only ``A`` and/or ``rho`` keeps the covariances' factorisation (checked and
        factorised once, when the covariances were set), so a gating update costs no Cholesky.
        ``factors`` = (L, L⁻¹), shapes (K, dθ, dθ): the lower Cholesky factors of the new ``cov``
        (symmetric) and their inverses, as :meth:`__init__` computes them
        (``np.linalg.cholesky``, :func:`cholesky_inverse`), if the caller has them (trusted, not
        checked again).
        """
        if cov is not None and factors is not None:
            new = self.replace(A=A, rho=rho)
            K, d, _ = self._A.shape
            cov = check_array(cov, "cov", (K, d, d))
            chol, chol_inv = factors
            new._cov, new._chol, new._chol_inv = map(_readonly, (cov, chol, chol_inv))
            new._logdet = _readonly(2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1))
            return new
        if cov is not None:
            return GaussianMixturePolicy(
                A=self._A if A is None else A,
                cov=cov,
                rho=self._rho if rho is None else rho,
                groups=self._groups,
            )
        new = object.__new__(GaussianMixturePolicy)
        new.__dict__.update(self.__dict__)
        K, d, p = self._A.shape
        if A is not None:
            new._A = _readonly(check_array(A, "A", (K, d, p)))
        if rho is not None:
            new._rho = _readonly(check_array(rho, "rho", self._rho.shape))
        return new

    # ------------------------------------------------------------------ attributes

    @property
    def A(self) -> np.ndarray:
        """Mean maps, shape (K, dθ, dx + 1) (read-only)."""
        return self._A

    @property
    def cov(self) -> np.ndarray:
        """Covariances, shape (K, dθ, dθ) (read-only)."""
        return self._cov

    @property
    def rho(self) -> np.ndarray:
        """Gating parameters, shape (K, dφ) (read-only)."""
        return self._rho

    @property
    def groups(self) -> np.ndarray:
        """Group label of each component, int array of shape (K,) (read-only)."""
        return self._groups

    @property
    def n_groups(self) -> int:
        """Number of distinct groups (1 for a plain mixture)."""
        return int(np.unique(self._groups).shape[0])

    @property
    def cholesky(self) -> np.ndarray:
        """Lower Cholesky factors of ``cov``, shape (K, dθ, dθ) (read-only)."""
        return self._chol

    @property
    def inverse_cholesky(self) -> np.ndarray:
        """L_j⁻¹ of the Cholesky factors, shape (K, dθ, dθ) (read-only)."""
        return self._chol_inv

    @property
    def precision(self) -> np.ndarray:
        """Inverse covariances Σ_j⁻¹, shape (K, dθ, dθ)."""
        return np.swapaxes(self._chol_inv, 1, 2) @ self._chol_inv

    @property
    def logdet_cov(self) -> np.ndarray:
        """log |Σ_j|, shape (K,)."""
        return self._logdet

    @property
    def n_components(self) -> int:
        """K, the number of sub-policies."""
        return self._A.shape[0]

    @property
    def dim_theta(self) -> int:
        """dθ, the parameter dimension."""
        return self._A.shape[1]

    @property
    def dim_context(self) -> int:
        """dx, the context dimension (0 for a context-free policy)."""
        return self._A.shape[2] - 1

    def __repr__(self) -> str:
        return (
            f"GaussianMixturePolicy(K={self.n_components}, dim_theta={self.dim_theta}, "
            f"dim_context={self.dim_context})"
        )

    # ------------------------------------------------------------------ checks

    def check_contexts(self, contexts: np.ndarray) -> np.ndarray:
        """Validated float copy of ``contexts`` (n, dx)."""
        return check_array(contexts, "contexts", (None, self.dim_context))

    def check_thetas(self, thetas: np.ndarray, n: int) -> np.ndarray:
        """Validated float copy of ``thetas`` (n, dθ); a length other than ``n`` names both."""
        arr = check_array(thetas, "thetas", (None, self.dim_theta))
        if arr.shape[0] != n:
            raise ValueError(
                f"thetas and contexts must have the same length: thetas has {arr.shape[0]} rows, "
                f"contexts {n}"
            )
        return arr

    def check_components(self, components: object, n: int) -> np.ndarray:
        """Validated int copy of ``components`` (n,), each in [0, K)."""
        arr = np.asarray(components)
        if arr.ndim != 1 or arr.shape[0] != n:
            raise ValueError(
                f"components must have shape ({n},), one sub-policy index per sample, "
                f"got {arr.shape}"
            )
        if arr.dtype.kind not in "iu":
            raise ValueError(f"components must be integers, got dtype {arr.dtype}")
        if n and (arr.min() < 0 or arr.max() >= self.n_components):
            raise ValueError(
                f"components must be in [0, {self.n_components}), got values in "
                f"[{arr.min()}, {arr.max()}]"
            )
        return arr.astype(np.intp)

    def group_mask(self, components: np.ndarray | None, n: int) -> np.ndarray | None:
        """(n, K) bool: component k shares sample i's group; None with one group (no mask).

        ``components`` are the sub-policies that drew the samples; required with several groups.
        """
        if self.n_groups == 1:
            return None
        if components is None:
            raise ValueError(
                f"components is required: the policy has {self.n_groups} groups of components "
                f"(groups={self._groups.tolist()}), and a sample's density depends on its group"
            )
        components = self.check_components(components, n)
        return self._groups[components][:, None] == self._groups[None, :]

    # ------------------------------------------------------------------ densities

    def means(self, contexts: np.ndarray) -> np.ndarray:
        """Sub-policy means μ_j(x_i), shape (n, K, dθ)."""
        psi = linear_features(self.check_contexts(contexts))
        return np.swapaxes(psi @ np.swapaxes(self._A, 1, 2), 0, 1)

    def gating_log_probs(self, contexts: np.ndarray) -> np.ndarray:
        """log π(j|x_i), shape (n, K)."""
        phi = quadratic_features(self.check_contexts(contexts))
        return log_softmax(phi @ self._rho.T, axis=1)

    def component_log_probs(self, contexts: np.ndarray, thetas: np.ndarray) -> np.ndarray:
        """log N(θ_i | μ_j(x_i), Σ_j) for every sample and component, shape (n, K)."""
        contexts = self.check_contexts(contexts)
        thetas = self.check_thetas(thetas, contexts.shape[0])
        return self._component_log_probs(contexts, thetas, np.arange(self.n_components))

    def _component_log_probs(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray
    ) -> np.ndarray:
        """Unchecked log densities of the given components, shape (n, len(components))."""
        return _log_density(
            thetas,
            linear_features(contexts),
            self._A[components],
            self._chol_inv[components],
            self._logdet[components],
        )

    # ------------------------------------------------------------------ sampling

    def sample(
        self,
        contexts: np.ndarray,
        rng: np.random.Generator,
        components: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Draw j_i ~ π(j|x_i) and θ_i ~ N(μ_j(x_i), Σ_j).

        Parameters
        ----------
        contexts : array, shape (n, dx)
        rng : numpy.random.Generator
        components : int array, shape (n,), optional
            Draw from these sub-policies instead of sampling them from the gating.

        Returns
        -------
        thetas : array, shape (n, dθ)
        components : int array, shape (n,)
        """
        contexts = self.check_contexts(contexts)
        rng = check_rng(rng)
        n: int = contexts.shape[0]
        if components is None:
            components = draw_components(self.gating_probs(contexts), rng)
        else:
            components = self.check_components(components, n)
        psi = linear_features(contexts)
        mean = np.einsum("ndp,np->nd", self._A[components], psi)
        eps = rng.standard_normal((n, self.dim_theta))
        thetas = mean + np.einsum("nij,nj->ni", self._chol[components], eps)
        return thetas, components.astype(np.intp)

    # ------------------------------------------------------------------ information measures

    def component_entropy(self) -> np.ndarray:
        """Differential entropies H(π_j) = ½ log|2πe Σ_j|, shape (K,)."""
        return 0.5 * (self._logdet + self.dim_theta * (_LOG_2PI + 1.0))

    def component_kl(
        self,
        other: GaussianMixturePolicy,
        contexts: np.ndarray,
        weights: np.ndarray | None = None,
    ) -> np.ndarray:
        """Expected KL(self_j || other_j) over contexts, per component, shape (K,).

        Parameters
        ----------
        other : GaussianMixturePolicy
            Same shapes as this policy (typically the policy before an update).
        contexts : array, shape (n, dx)
        weights : array, shape (n, K) or (n,), optional
            Context weights of each component's expectation (normalised per component here);
            LaDiPS uses the old gating probabilities q(j|x_i). Default: uniform.
        """
        self._check_same_shape(other)
        contexts = self.check_contexts(contexts)
        n, K = contexts.shape[0], self.n_components
        w = np.ones((n, K)) if weights is None else np.asarray(weights, dtype=float)
        if w.ndim == 1:
            w = np.broadcast_to(w[:, None], (n, K))
        total = w.sum(axis=0, keepdims=True)
        w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 1.0 / n)
        psi = linear_features(contexts)
        moment = weighted_outer_sums(w, psi, psi)
        return expected_gaussian_kl(
            self._A, self._cov, self._logdet, other._A, other.precision, other._logdet, moment
        )

    def gating_kl(self, other: GaussianMixturePolicy, contexts: np.ndarray) -> float:
        """mean_i KL(self(·|x_i) || other(·|x_i)) of the gatings."""
        self._check_same_shape(other)
        log_p = self.gating_log_probs(contexts)
        return gating_kl_and_entropy(log_p, other.gating_log_probs(contexts))[0]

    def gating_entropy(self, contexts: np.ndarray) -> float:
        """mean_i H(π(·|x_i)) of the gating, in nats."""
        log_p = self.gating_log_probs(contexts)
        return gating_kl_and_entropy(log_p, log_p)[1]

    def _check_same_shape(self, other: GaussianMixturePolicy) -> None:
        if not isinstance(other, GaussianMixturePolicy) or other._A.shape != self._A.shape:
            raise ValueError("other must be a GaussianMixturePolicy of the same shape")

    # ------------------------------------------------------------------ persistence

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The parameters as named arrays (``{prefix}A``, ``cov``, ``rho``, ``groups``).

        The layout a run's result file stores its final policy in (``prefix="policy_"``); an exact
        round trip with :meth:`from_arrays`.
        """
        return {
            f"{prefix}A": np.array(self._A),
            f"{prefix}cov": np.array(self._cov),
            f"{prefix}rho": np.array(self._rho),
            f"{prefix}groups": np.array(self._groups),
        }

    @classmethod
    def from_arrays(
        cls, arrays: Mapping[str, np.ndarray], prefix: str = ""
    ) -> GaussianMixturePolicy:
        """The policy stored by :meth:`to_arrays` (``groups`` optional: one group)."""
        return cls(
            A=arrays[f"{prefix}A"],
            cov=arrays[f"{prefix}cov"],
            rho=arrays[f"{prefix}rho"],
            groups=arrays.get(f"{prefix}groups"),
        )

    def to_bytes(self) -> bytes:
        """The policy as ``.npz`` bytes (exact round trip with :meth:`from_bytes`)."""
        return npz_bytes(
            {
                "format": np.array(_FORMAT),
                "A": self._A,
                "cov": self._cov,
                "rho": self._rho,
                "groups": self._groups.astype(np.int64),
            }
        )

    @classmethod
    def from_bytes(cls, data: bytes, *, source: str = "data") -> GaussianMixturePolicy:
        """Policy from :meth:`to_bytes` output; a corrupt input raises ``ValueError``."""
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as f:
                if str(f["format"]) not in _FORMATS_READ:
                    raise ValueError(f"{source} is not a saved GaussianMixturePolicy")
                groups = f["groups"] if "groups" in f.files else None
                return cls(A=f["A"], cov=f["cov"], rho=f["rho"], groups=groups)
        except (OSError, KeyError, EOFError, zipfile.BadZipFile) as err:
            raise ValueError(f"{source} is not a readable saved policy: {err}") from None

    def save(self, path: str | os.PathLike) -> None:
        """Save to a ``.npz`` file, atomically."""
        atomic_write_bytes(path, self.to_bytes())

    @classmethod
    def load(cls, path: str | os.PathLike) -> GaussianMixturePolicy:
        """Load a policy saved with :meth:`save`."""
        return cls.from_bytes(Path(path).read_bytes(), source=str(path))

    def equals(self, other: object) -> bool:
        """Bit-for-bit equality of the parameters."""
        return (
            isinstance(other, GaussianMixturePolicy)
            and np.array_equal(self._A, other._A)
            and np.array_equal(self._cov, other._cov)
            and np.array_equal(self._rho, other._rho)
            and np.array_equal(self._groups, other._groups)
        )


def log_probs_of(
    policies: list[GaussianMixturePolicy],
    contexts: np.ndarray,
    thetas: np.ndarray,
    components: np.ndarray | None = None,
) -> np.ndarray:
    """log π_t(θ_i|x_i) of several policies of the same shapes and groups, shape (n, T): their
    :meth:`~GaussianMixturePolicy.log_prob` columns, the T·K components evaluated together."""
    first = policies[0]
    contexts = first.check_contexts(contexts)
    n, T, K = contexts.shape[0], len(policies), first.n_components
    thetas = first.check_thetas(thetas, n)

    def stacked(name: str) -> np.ndarray:
        return np.concatenate([getattr(policy, name) for policy in policies])

    gating = quadratic_features(contexts) @ stacked("_rho").T
    log_gating = log_softmax(gating.reshape(n, T, K), axis=2)
    log_components = _log_density(
        thetas,
        linear_features(contexts),
        stacked("_A"),
        stacked("_chol_inv"),
        stacked("_logdet"),
    )
    joint = log_gating + log_components.reshape(n, T, K)
    mask = first.group_mask(components, n)
    if mask is not None:
        joint = np.where(mask[:, None, :], joint, -np.inf)
    return logsumexp(joint, axis=2)
