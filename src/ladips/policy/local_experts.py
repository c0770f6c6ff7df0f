r"""The local mixture of experts of SVSL (docs/algorithms.md §11.1).

.. math::

    \pi(\theta, c) = \sum_o \pi(o)\, \pi(c|o)\, \pi(\theta|c, o), \qquad
    \pi(c|o) = \mathcal N(c \mid m_o, S_o), \qquad
    \pi(\theta|c, o) = \mathcal N(\theta \mid A_o \psi(c), \Sigma_o),

with a categorical π(o) stored as log π(o), ψ(c) = (c, 1), and the gating by Bayes,

.. math::

    \log \pi(o|c) = \log \pi(o) + \log \pi(c|o) - \log \sum_{o'} \pi(o')\, \pi(c|o').

Every component owns a region of contexts (its π(c|o), a curriculum for the learner) next to its
linear-Gaussian expert. The experts use the layout of
:class:`~ladips.policy.mixture.GaussianMixturePolicy` (``A`` (K, dθ, dc+1), ``cov`` (K, dθ, dθ),
``groups``) and are held as one; the context distribution π(c) = Σ_o π(o) π(c|o) is held as a
context-free ``GaussianMixturePolicy`` over c (means ``m_o``, covariances ``S_o``, gating log π(o)), so
that the context densities, the Bayes gating (the responsibilities of that mixture) and context
sampling are the same vectorised, log-space, Cholesky-factor code. A policy is immutable.
"""

from __future__ import annotations

import io
import os
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._io import atomic_write_bytes, npz_bytes
from .._math import logsumexp
from .._validation import check_array, check_count, check_rng
from ._densities import MixtureDensities, draw_components
from .features import n_quadratic_features
from .mixture import GaussianMixturePolicy

__all__ = ["ComponentStart", "LocalExpertsPolicy", "as_mixture", "policy_from_arrays"]

_FORMAT = "ladips.LocalExpertsPolicy/1"
_LOG_2PI = np.log(2.0 * np.pi)
_WEIGHT_TOLERANCE = 1e-9
"""|log Σ_o π(o)| allowed in ``log_weights``."""


def _context_mixture(
    context_mean: np.ndarray, context_cov: np.ndarray, log_weights: np.ndarray
) -> GaussianMixturePolicy:
    """π(c) as a context-free mixture over c (dθ of the mixture = dc)."""
    try:
        return GaussianMixturePolicy(
            A=context_mean[:, :, None], cov=context_cov, rho=log_weights[:, None]
        )
    except ValueError as err:
        raise ValueError(f"context_cov is not a stack of covariances: {err}") from None


def _check_log_weights(log_weights: object, K: int) -> np.ndarray:
    if log_weights is None:
        return np.full(K, -np.log(K))
    arr = check_array(log_weights, "log_weights", (K,))
    total = float(logsumexp(arr))
    if abs(total) > _WEIGHT_TOLERANCE:
        raise ValueError(
            f"log_weights must be log-probabilities (Σ exp = 1 within {_WEIGHT_TOLERANCE}), "
            f"got log Σ exp = {total:.3g}"
        )
    return arr


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class LocalExpertsPolicy(MixtureDensities):
    """K components, each a Gaussian context distribution π(c|o) and a linear-Gaussian expert.

    Parameters
    ----------
    A : array, shape (K, dθ, dc + 1)
        Expert mean maps: μ_o(c) = A_o (c, 1); dc ≥ 1.
    cov : array, shape (K, dθ, dθ)
        Expert covariances Σ_o (symmetric positive definite).
    context_mean : array, shape (K, dc)
        Means m_o of the context distributions.
    context_cov : array, shape (K, dc, dc)
        Covariances S_o of the context distributions (symmetric positive definite).
    log_weights : array, shape (K,), optional
        log π(o), finite, with Σ_o π(o) = 1 within 1e-9; default uniform.
    groups : int array, shape (K,), optional
        Group label of each expert, as for :class:`GaussianMixturePolicy` (default one group).

    Raises
    ------
    ValueError
        If a shape does not fit, an entry is not finite, a covariance is not symmetric positive
        definite or the weights are not log-probabilities; the message names the argument.

    Examples
    --------
    >>> import numpy as np
    >>> policy = LocalExpertsPolicy(
    ...     A=np.zeros((2, 3, 2)), cov=np.stack([np.eye(3)] * 2),
    ...     context_mean=np.array([[-1.0], [1.0]]), context_cov=np.stack([np.eye(1)] * 2))
    >>> contexts, components = policy.sample_contexts(4, np.random.default_rng(0))
    >>> thetas, _ = policy.sample(contexts, np.random.default_rng(1))
    >>> contexts.shape, thetas.shape
    ((4, 1), (4, 3))
    >>> bool(np.allclose(policy.gating_probs(contexts).sum(axis=1), 1.0))
    True
    """

    def __init__(
        self,
        A: np.ndarray,
        cov: np.ndarray,
        context_mean: np.ndarray,
        context_cov: np.ndarray,
        log_weights: np.ndarray | None = None,
        groups: np.ndarray | None = None,
    ) -> None:
        experts = GaussianMixturePolicy(A=A, cov=cov, groups=groups)
        K, dc = experts.n_components, experts.dim_context
        if dc < 1:
            raise ValueError(
                f"A must have shape (K, dθ, dc + 1) with dc ≥ 1: a local expert needs a context, "
                f"got {experts.A.shape}"
            )
        context_mean = check_array(context_mean, "context_mean", (K, dc))
        context_cov = check_array(context_cov, "context_cov", (K, dc, dc))
        log_weights = _check_log_weights(log_weights, K)
        self._experts = experts
        self._contexts = _context_mixture(context_mean, context_cov, log_weights)
        self._context_mean = _readonly(context_mean)
        self._log_weights = _readonly(log_weights)

    def __setstate__(self, state: dict[str, object]) -> None:
        # unpickled arrays are writable; a policy's are read-only
        self.__dict__.update(state)
        for value in self.__dict__.values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    # ------------------------------------------------------------------ construction

    def replace(
        self,
        *,
        A: np.ndarray | None = None,
        cov: np.ndarray | None = None,
        context_mean: np.ndarray | None = None,
        context_cov: np.ndarray | None = None,
        log_weights: np.ndarray | None = None,
    ) -> LocalExpertsPolicy:
        """New policy with some arrays replaced (this one is unchanged; the groups are kept)."""
        return LocalExpertsPolicy(
            A=self.A if A is None else A,
            cov=self.cov if cov is None else cov,
            context_mean=self._context_mean if context_mean is None else context_mean,
            context_cov=self.context_cov if context_cov is None else context_cov,
            log_weights=self._log_weights if log_weights is None else log_weights,
            groups=self.groups,
        )

    def select(self, components: Sequence[int] | np.ndarray) -> LocalExpertsPolicy:
        """The policy of the given components (in this order), π(o) renormalised over them.

        Parameters
        ----------
        components : int array, shape (k,) with k ≥ 1, or bool array, shape (K,)
        """
        idx = np.asarray(components)
        if idx.dtype == bool:
            if idx.shape != (self.n_components,):
                raise ValueError(
                    f"components as a mask must have shape ({self.n_components},), got {idx.shape}"
                )
            idx = np.flatnonzero(idx)
        if idx.ndim != 1 or idx.size == 0:
            raise ValueError(
                f"components must select at least one component, as indices (k,) or a mask "
                f"({self.n_components},), got shape {idx.shape}"
            )
        idx = self._experts.check_components(idx, idx.shape[0])
        log_w = self._log_weights[idx]
        return LocalExpertsPolicy(
            A=self.A[idx],
            cov=self.cov[idx],
            context_mean=self._context_mean[idx],
            context_cov=self.context_cov[idx],
            log_weights=log_w - logsumexp(log_w),
            groups=self.groups[idx],
        )

    def append(
        self, other: LocalExpertsPolicy, log_weights: np.ndarray | None = None
    ) -> LocalExpertsPolicy:
        """The components of this policy followed by those of ``other``.

        Parameters
        ----------
        other : LocalExpertsPolicy
            Same dθ and dc.
        log_weights : array, shape (K + K',), optional
            log π(o) of the result; default uniform.
        """
        if not isinstance(other, LocalExpertsPolicy) or (other.dim_theta, other.dim_context) != (
            self.dim_theta,
            self.dim_context,
        ):
            raise ValueError(
                f"other must be a LocalExpertsPolicy with dim_theta={self.dim_theta} and "
                f"dim_context={self.dim_context}"
            )
        return LocalExpertsPolicy(
            A=np.concatenate([self.A, other.A]),
            cov=np.concatenate([self.cov, other.cov]),
            context_mean=np.concatenate([self._context_mean, other.context_mean]),
            context_cov=np.concatenate([self.context_cov, other.context_cov]),
            log_weights=log_weights,
            groups=np.concatenate([self.groups, other.groups]),
        )

    def as_mixture(self) -> GaussianMixturePolicy:
        r"""The conditional policy π(θ|c) = Σ_o π(o|c) π(θ|c, o) as a :class:`GaussianMixturePolicy`.

        The Bayes gating is a softmax over the quadratic features φ(c) = (1, c, triu(c cᵀ)): with
        P_o = S_o⁻¹, log π(o) + log π(c|o) = ρ_oᵀ φ(c) for

        .. math::

            \rho_o = \big(\log\pi(o) - \tfrac12(d_c\log 2\pi + \log|S_o| + m_o^\top P_o m_o),\;
            P_o m_o,\; -\tfrac12 (P_o)_{aa}\ (a = b),\; -(P_o)_{ab}\ (a < b)\big).

        Its gating equals :meth:`gating_probs` up to rounding; the runner's per-component
        evaluation and the figures read this form.
        """
        dc = self.dim_context
        prec = self._contexts.precision  # (K, dc, dc)
        pm = np.einsum("kab,kb->ka", prec, self._context_mean)
        a, b = np.triu_indices(dc)
        rho = np.empty((self.n_components, n_quadratic_features(dc)))
        rho[:, 0] = self._log_weights - 0.5 * (
            dc * _LOG_2PI
            + self._contexts.logdet_cov
            + np.einsum("ka,ka->k", pm, self._context_mean)
        )
        rho[:, 1 : 1 + dc] = pm
        rho[:, 1 + dc :] = np.where(a == b, -0.5, -1.0) * prec[:, a, b]
        return self._experts.replace(rho=rho)

    # ------------------------------------------------------------------ attributes

    @property
    def A(self) -> np.ndarray:
        """Expert mean maps, shape (K, dθ, dc + 1) (read-only)."""
        return self._experts.A

    @property
    def cov(self) -> np.ndarray:
        """Expert covariances Σ_o, shape (K, dθ, dθ) (read-only)."""
        return self._experts.cov

    @property
    def cholesky(self) -> np.ndarray:
        """Lower Cholesky factors of ``cov``, shape (K, dθ, dθ) (read-only)."""
        return self._experts.cholesky

    @property
    def precision(self) -> np.ndarray:
        """Σ_o⁻¹, shape (K, dθ, dθ)."""
        return self._experts.precision

    @property
    def logdet_cov(self) -> np.ndarray:
        """log |Σ_o|, shape (K,)."""
        return self._experts.logdet_cov

    @property
    def context_mean(self) -> np.ndarray:
        """Context means m_o, shape (K, dc) (read-only)."""
        return self._context_mean

    @property
    def context_cov(self) -> np.ndarray:
        """Context covariances S_o, shape (K, dc, dc) (read-only)."""
        return self._contexts.cov

    @property
    def context_cholesky(self) -> np.ndarray:
        """Lower Cholesky factors of ``context_cov``, shape (K, dc, dc) (read-only)."""
        return self._contexts.cholesky

    @property
    def context_precision(self) -> np.ndarray:
        """S_o⁻¹, shape (K, dc, dc)."""
        return self._contexts.precision

    @property
    def logdet_context_cov(self) -> np.ndarray:
        """log |S_o|, shape (K,)."""
        return self._contexts.logdet_cov

    @property
    def log_weights(self) -> np.ndarray:
        """log π(o), shape (K,) (read-only)."""
        return self._log_weights

    @property
    def weights(self) -> np.ndarray:
        """π(o), shape (K,)."""
        return np.exp(self._log_weights)

    @property
    def groups(self) -> np.ndarray:
        """Group label of each expert, int array of shape (K,) (read-only)."""
        return self._experts.groups

    @property
    def n_groups(self) -> int:
        """Number of distinct groups (1 for a plain mixture)."""
        return self._experts.n_groups

    @property
    def n_components(self) -> int:
        """K, the number of components."""
        return self._experts.n_components

    @property
    def dim_theta(self) -> int:
        """dθ, the parameter dimension."""
        return self._experts.dim_theta

    @property
    def dim_context(self) -> int:
        """dc, the context dimension (≥ 1)."""
        return self._experts.dim_context

    def __repr__(self) -> str:
        return (
            f"LocalExpertsPolicy(K={self.n_components}, dim_theta={self.dim_theta}, "
            f"dim_context={self.dim_context})"
        )

    # ------------------------------------------------------------------ context distribution

    def _no_context(self, n: int) -> np.ndarray:
        return np.empty((n, 0))

    def context_log_probs(self, contexts: np.ndarray) -> np.ndarray:
        """log π(c_i|o) for every context and component, shape (n, K)."""
        contexts = self._experts.check_contexts(contexts)
        return self._contexts.component_log_probs(self._no_context(contexts.shape[0]), contexts)

    def context_log_prob(self, contexts: np.ndarray) -> np.ndarray:
        """log π(c_i) = log Σ_o π(o) π(c_i|o), shape (n,)."""
        contexts = self._experts.check_contexts(contexts)
        return self._contexts.log_prob(self._no_context(contexts.shape[0]), contexts)

    def gating_log_probs(self, contexts: np.ndarray) -> np.ndarray:
        """log π(o|c_i) by Bayes, shape (n, K)."""
        contexts = self._experts.check_contexts(contexts)
        joint = self._contexts.joint_log_probs(self._no_context(contexts.shape[0]), contexts)
        return joint - logsumexp(joint, axis=1, keepdims=True)

    def sample_contexts(
        self,
        n: int,
        rng: np.random.Generator,
        components: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Draw o_i ~ π(o) and c_i ~ π(c|o_i): the model's own context distribution (a curriculum).

        Parameters
        ----------
        n : int
        rng : numpy.random.Generator
        components : int array, shape (n,), optional
            Draw from these components' context distributions instead of sampling them from π(o).

        Returns
        -------
        contexts : array, shape (n, dc)
        components : int array, shape (n,)
        """
        if isinstance(n, bool | np.bool_) or int(n) != n or n < 0:
            raise ValueError(f"n must be an integer ≥ 0, got {n!r}")
        return self._contexts.sample(self._no_context(int(n)), check_rng(rng), components)

    # ------------------------------------------------------------------ experts

    def means(self, contexts: np.ndarray) -> np.ndarray:
        """Expert means μ_o(c_i), shape (n, K, dθ)."""
        return self._experts.means(contexts)

    def component_log_probs(self, contexts: np.ndarray, thetas: np.ndarray) -> np.ndarray:
        """log N(θ_i | μ_o(c_i), Σ_o) for every sample and component, shape (n, K)."""
        return self._experts.component_log_probs(contexts, thetas)

    def group_mask(self, components: np.ndarray | None, n: int) -> np.ndarray | None:
        """(n, K) bool: expert k shares sample i's group; None with one group (the experts')."""
        return self._experts.group_mask(components, n)

    def sample(
        self,
        contexts: np.ndarray,
        rng: np.random.Generator,
        components: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Draw o_i ~ π(o|c_i) (Bayes gating) and θ_i ~ N(μ_o(c_i), Σ_o), for contexts of the task.

        Parameters
        ----------
        contexts : array, shape (n, dc)
        rng : numpy.random.Generator
        components : int array, shape (n,), optional
            Draw from these experts instead of sampling them from the gating.

        Returns
        -------
        thetas : array, shape (n, dθ)
        components : int array, shape (n,)
        """
        rng = check_rng(rng)
        if components is None:
            components = draw_components(self.gating_probs(contexts), rng)
        return self._experts.sample(contexts, rng, components=components)

    # ------------------------------------------------------------------ information measures

    def component_entropy(self) -> np.ndarray:
        """Expert entropies H(π(θ|c, o)) = ½ log|2πe Σ_o|, shape (K,)."""
        return self._experts.component_entropy()

    def context_entropy(self) -> np.ndarray:
        """Context entropies H(π(c|o)) = ½ log|2πe S_o|, shape (K,)."""
        return self._contexts.component_entropy()

    def weight_entropy(self) -> float:
        """H(π(o)) in nats."""
        return float(-np.sum(self.weights * self._log_weights))

    def component_kl(
        self,
        other: LocalExpertsPolicy,
        contexts: np.ndarray,
        weights: np.ndarray | None = None,
    ) -> np.ndarray:
        """Expected KL(self_o ‖ other_o) of the experts over contexts, shape (K,)
        (:meth:`GaussianMixturePolicy.component_kl`; ``weights`` (n, K) or (n,), default uniform)."""
        self._check_same_shape(other)
        return self._experts.component_kl(other._experts, contexts, weights)

    def context_kl(self, other: LocalExpertsPolicy) -> np.ndarray:
        """KL(π(c|o) ‖ π'(c|o)) per component, shape (K,)."""
        self._check_same_shape(other)
        return self._contexts.component_kl(other._contexts, self._no_context(1))

    def weight_kl(self, other: LocalExpertsPolicy) -> float:
        """KL(π(o) ‖ π'(o))."""
        self._check_same_shape(other)
        return float(np.sum(self.weights * (self._log_weights - other._log_weights)))

    def _check_same_shape(self, other: object) -> None:
        if not isinstance(other, LocalExpertsPolicy) or other.A.shape != self.A.shape:
            raise ValueError("other must be a LocalExpertsPolicy of the same shape")

    # ------------------------------------------------------------------ persistence

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The parameters as named arrays (``{prefix}A``, ``cov``, ``groups``, ``context_mean``,
        ``context_cov``, ``log_weights``); an exact round trip with :meth:`from_arrays`."""
        arrays = {
            "A": self.A,
            "cov": self.cov,
            "groups": self.groups,
            "context_mean": self._context_mean,
            "context_cov": self.context_cov,
            "log_weights": self._log_weights,
        }
        return {f"{prefix}{key}": np.array(value) for key, value in arrays.items()}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], prefix: str = "") -> LocalExpertsPolicy:
        """The policy stored by :meth:`to_arrays` (``groups`` optional: one group)."""
        return cls(
            A=arrays[f"{prefix}A"],
            cov=arrays[f"{prefix}cov"],
            context_mean=arrays[f"{prefix}context_mean"],
            context_cov=arrays[f"{prefix}context_cov"],
            log_weights=arrays[f"{prefix}log_weights"],
            groups=arrays.get(f"{prefix}groups"),
        )

    def to_bytes(self) -> bytes:
        """The policy as ``.npz`` bytes (exact round trip with :meth:`from_bytes`)."""
        arrays = self.to_arrays()
        arrays["groups"] = arrays["groups"].astype(np.int64)
        arrays["format"] = np.array(_FORMAT)
        return npz_bytes(arrays)

    @classmethod
    def from_bytes(cls, data: bytes, *, source: str = "data") -> LocalExpertsPolicy:
        """Policy from :meth:`to_bytes` output; a corrupt input raises ``ValueError``."""
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as f:
                arrays = {key: f[key] for key in f.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
            raise ValueError(f"{source} is not a readable saved policy: {err}") from None
        if "format" not in arrays or str(arrays["format"]) != _FORMAT:
            raise ValueError(f"{source} is not a saved LocalExpertsPolicy")
        try:
            return cls.from_arrays(arrays)
        except KeyError as err:
            raise ValueError(f"{source} is not a readable saved policy: {err} is missing") from None

    def save(self, path: str | os.PathLike) -> None:
        """Save to a ``.npz`` file, atomically."""
        atomic_write_bytes(path, self.to_bytes())

    @classmethod
    def load(cls, path: str | os.PathLike) -> LocalExpertsPolicy:
        """Load a policy saved with :meth:`save`."""
        return cls.from_bytes(Path(path).read_bytes(), source=str(path))

    def equals(self, other: object) -> bool:
        """Bit-for-bit equality of the parameters."""
        if not isinstance(other, LocalExpertsPolicy):
            return False
        mine, theirs = self.to_arrays(), other.to_arrays()
        return all(np.array_equal(mine[key], theirs[key]) for key in mine)


@dataclass(frozen=True)
class ComponentStart:
    """Where SVSL's components start: the initial model and every added component.

    A component starts with the expert (``expert_A``, ``expert_cov``) and a context distribution
    N(m, ``context_cov``). :meth:`draw` draws its mean m ~ N(``context_mean_loc``,
    diag(``context_mean_std``²)) (the authors' rule); :meth:`draw_uncovered` takes the candidate of
    least model context density π(c) among candidates uniform in ``context_bounds``
    (docs/algorithms.md §11.6.1).

    A start may hold one expert per group (``expert_A`` (G, dθ, dc + 1), ``expert_cov``
    (G, dθ, dθ)): the component of index j then starts with the expert of group j mod G and has
    that group (a task that reads a sample's group from its component index, such as table tennis's
    stroke, keeps reading it right as long as no component is removed from the middle).

    Attributes
    ----------
    expert_A : array, shape (dθ, dc + 1) or (G, dθ, dc + 1)
    expert_cov : array, shape (dθ, dθ) or (G, dθ, dθ)
    context_mean_loc, context_mean_std : array, shape (dc,)
    context_cov : array, shape (dc, dc)
    context_bounds : array, shape (2, dc), optional
        The box ((low...), (high...)) of :meth:`draw_uncovered`'s candidates (the task's box).
    """

    expert_A: np.ndarray
    expert_cov: np.ndarray
    context_mean_loc: np.ndarray
    context_mean_std: np.ndarray
    context_cov: np.ndarray
    context_bounds: np.ndarray | None = None

    def __post_init__(self) -> None:
        expert_A = check_array(self.expert_A, "expert_A")
        if expert_A.ndim not in (2, 3) or expert_A.shape[-1] < 2 or 0 in expert_A.shape:
            raise ValueError(
                "expert_A must have shape (dθ, dc + 1) or (G, dθ, dc + 1) with dc ≥ 1, got "
                f"{expert_A.shape}"
            )
        d, dc = expert_A.shape[-2], expert_A.shape[-1] - 1
        checked = {
            "expert_A": expert_A,
            "expert_cov": check_array(self.expert_cov, "expert_cov", (*expert_A.shape[:-2], d, d)),
            "context_mean_loc": check_array(self.context_mean_loc, "context_mean_loc", (dc,)),
            "context_mean_std": check_array(self.context_mean_std, "context_mean_std", (dc,)),
            "context_cov": check_array(self.context_cov, "context_cov", (dc, dc)),
        }
        if np.any(checked["context_mean_std"] < 0):
            raise ValueError("context_mean_std must be ≥ 0")
        if self.context_bounds is not None:
            bounds = check_array(self.context_bounds, "context_bounds", (2, dc))
            if np.any(bounds[0] > bounds[1]):
                raise ValueError("context_bounds must be (low, high) with low ≤ high")
            checked["context_bounds"] = bounds
        try:
            GaussianMixturePolicy(
                A=expert_A.reshape(-1, d, dc + 1), cov=checked["expert_cov"].reshape(-1, d, d)
            )
        except ValueError as err:
            raise ValueError(f"expert_cov is not a covariance: {err}") from None
        _context_mixture(
            checked["context_mean_loc"][None], checked["context_cov"][None], np.zeros(1)
        )
        for name, value in checked.items():
            object.__setattr__(self, name, _readonly(value))

    @property
    def n_groups(self) -> int:
        """G, the number of experts (1 for a start with one expert)."""
        return 1 if self.expert_A.ndim == 2 else self.expert_A.shape[0]

    @property
    def expert_shape(self) -> tuple[int, int]:
        """(dθ, dc + 1), the shape of one expert's ``A``."""
        return self.expert_A.shape[-2], self.expert_A.shape[-1]

    def draw(self, K: int, rng: np.random.Generator, *, first: int = 0) -> LocalExpertsPolicy:
        """K components started here, context means drawn with ``rng``, uniform π(o); they are the
        components of indices ``first``, …, ``first`` + K − 1 (:meth:`at`)."""
        K = check_count(K, "K")
        means = check_rng(rng).normal(
            self.context_mean_loc, self.context_mean_std, size=(K, self.context_mean_loc.shape[0])
        )
        return self.at(means, first=first)

    def draw_uncovered(
        self, policy: LocalExpertsPolicy, n_candidates: int, rng: np.random.Generator
    ) -> LocalExpertsPolicy:
        """One component whose context mean is where ``policy`` covers the box worst, started as
        the component of index K (``policy``'s K), to be appended to it.

        Draws ``n_candidates`` contexts uniform in ``context_bounds`` and takes the one of least
        log π(c) = log Σ_o π(o) π(c|o) under ``policy`` (the first on ties).

        Parameters
        ----------
        policy : LocalExpertsPolicy
            The current model, of the start's dimensions.
        n_candidates : int
            M ≥ 1 (M = 1: a context mean uniform in the box).
        rng : numpy.random.Generator

        Returns
        -------
        LocalExpertsPolicy with one component (weight 1).
        """
        n_candidates = check_count(n_candidates, "n_candidates")
        if self.context_bounds is None:
            raise ValueError(
                "draw_uncovered needs the start's context_bounds (the box of its candidates)"
            )
        if (policy.dim_theta, policy.dim_context + 1) != self.expert_shape:
            raise ValueError(
                f"policy has dθ = {policy.dim_theta}, dc = {policy.dim_context}; the start's "
                f"experts have shape {self.expert_shape}"
            )
        low, high = self.context_bounds
        candidates = check_rng(rng).uniform(low, high, size=(n_candidates, low.shape[0]))
        best = int(np.argmin(policy.context_log_prob(candidates)))
        return self.at(candidates[best : best + 1], first=policy.n_components)

    def at(self, context_means: np.ndarray, *, first: int = 0) -> LocalExpertsPolicy:
        """Components started here with the context means ``context_means`` (K, dc), uniform π(o).

        They are the components of indices ``first``, …, ``first`` + K − 1: with G experts,
        component j has the expert and the group j mod G.
        """
        means = check_array(context_means, "context_means", (None, self.context_mean_loc.shape[0]))
        K, (d, dc1) = means.shape[0], self.expert_shape
        index = (int(first) + np.arange(K)) % self.n_groups
        return LocalExpertsPolicy(
            A=self.expert_A.reshape(-1, d, dc1)[index],
            cov=self.expert_cov.reshape(-1, d, d)[index],
            context_mean=means,
            context_cov=np.broadcast_to(self.context_cov, (K, *self.context_cov.shape)),
            groups=index if self.n_groups > 1 else None,
        )


def policy_from_arrays(
    arrays: Mapping[str, np.ndarray], prefix: str = ""
) -> GaussianMixturePolicy | LocalExpertsPolicy:
    """The policy stored by ``to_arrays(prefix)`` of either class: a :class:`LocalExpertsPolicy`
    where the arrays hold context distributions (``{prefix}context_mean``), else a
    :class:`~ladips.policy.mixture.GaussianMixturePolicy`."""
    if f"{prefix}context_mean" in arrays:
        return LocalExpertsPolicy.from_arrays(arrays, prefix)
    return GaussianMixturePolicy.from_arrays(arrays, prefix)


def as_mixture(policy: GaussianMixturePolicy | LocalExpertsPolicy) -> GaussianMixturePolicy:
    """``policy`` as a softmax-gated mixture: a local mixture of experts in its softmax form
    (:meth:`LocalExpertsPolicy.as_mixture`), a mixture as it is."""
    return policy.as_mixture() if isinstance(policy, LocalExpertsPolicy) else policy
