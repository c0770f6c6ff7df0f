"""What a learner that chooses its training contexts (a curriculum learner, e.g. SVSL) needs.

* :func:`check_curriculum_task` — the box of contexts a task accepts (``context_bounds``), or a
  clear error for a task that declares none;
* :class:`SampleBuffer` — a component's newest (context, θ, reward) samples, first in first out,
  with the balance-heuristic weights that correct for the component's older versions that drew
  them (docs/algorithms.md §6, §11.7);
* :class:`ComponentVersion` — one version of a component, π(c|o) π(θ|c, o), as a buffer's
  behaviour density.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._math import effective_sample_size
from .._validation import check_array
from ..policy.features import linear_features
from ..policy.local_experts import LocalExpertsPolicy
from ..policy.mixture import cholesky_inverse, gaussian_log_density
from .reuse import balance_weights, used_sources

__all__ = ["ComponentVersion", "SampleBuffer", "check_curriculum_task"]


def check_curriculum_task(task: object, policy: LocalExpertsPolicy) -> np.ndarray:
    """The box of contexts ``task`` accepts, ``context_bounds`` (2, dc), or a ``ValueError``.

    A learner that chooses its training contexts needs the task to say which contexts it accepts.
    """
    bounds = getattr(task, "context_bounds", None)
    if bounds is None:
        raise ValueError(
            f"task {type(task).__name__} does not declare the contexts it accepts "
            "(context_bounds), so a learner that chooses its training contexts (SVSL) cannot run "
            "on it; use a learner that takes the task's contexts (LaDiPS, HiREPS, ContextualMORE)"
        )
    return check_array(bounds, "task.context_bounds", (2, policy.dim_context))


@dataclass(frozen=True)
class ComponentVersion:
    """Component o of a model as the joint density π(c|o) π(θ|c, o) of the samples it drew.

    Attributes
    ----------
    context_mean : array, shape (dc, 1)
    context_factors : (array (dc, dc), array (dc, dc))
        The context covariance's lower Cholesky factor and its inverse.
    A : array, shape (dθ, dc + 1)
    expert_factors : (array (dθ, dθ), array (dθ, dθ))
        The expert covariance's lower Cholesky factor and its inverse.
    """

    context_mean: np.ndarray
    context_factors: tuple[np.ndarray, np.ndarray]
    A: np.ndarray
    expert_factors: tuple[np.ndarray, np.ndarray]

    @classmethod
    def of(cls, policy: LocalExpertsPolicy, o: int) -> ComponentVersion:
        """Component ``o`` of ``policy``."""
        Lc, L = policy.context_cholesky[o], policy.cholesky[o]
        return cls(
            policy.context_mean[o][:, None],
            (Lc, cholesky_inverse(Lc)),
            policy.A[o],
            (L, cholesky_inverse(L)),
        )

    def log_density(self, contexts: np.ndarray, thetas: np.ndarray) -> np.ndarray:
        """log π(c_i|o) + log π(θ_i|c_i, o), shape (n,)."""
        ones = np.ones((contexts.shape[0], 1))
        # the covariance argument is not read when its factors are given
        log_c = gaussian_log_density(
            contexts, ones, self.context_mean, self.context_factors[0], self.context_factors
        )
        psi = linear_features(contexts)
        return log_c + gaussian_log_density(
            thetas, psi, self.A, self.expert_factors[0], self.expert_factors
        )


@dataclass
class SampleBuffer:
    """A FIFO of a component's newest samples: contexts (n, dc), thetas (n, dθ), rewards (n,).

    :meth:`push` appends and keeps the newest ``capacity`` rows. Pushed with the
    :class:`ComponentVersion` that drew them, the buffer also keeps every row's log density under
    each version that drew a kept row (``log_density`` (n, T), ``source`` (n,) the column of the
    row's own version; the version of the newest push is always the last column), from which
    :meth:`importance` gives the balance-heuristic weights.
    """

    contexts: np.ndarray
    thetas: np.ndarray
    rewards: np.ndarray
    source: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.intp))
    log_density: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    versions: list[ComponentVersion] = field(default_factory=list)
    _importance: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _ess: float = field(default=0.0, init=False, repr=False, compare=False)

    @classmethod
    def empty(cls, dc: int, d: int) -> SampleBuffer:
        return cls(np.empty((0, dc)), np.empty((0, d)), np.empty(0))

    @property
    def n(self) -> int:
        return self.rewards.shape[0]

    def clear(self) -> None:
        """Drop every sample and version."""
        self._importance = None
        self.contexts, self.thetas, self.rewards = (
            self.contexts[:0],
            self.thetas[:0],
            self.rewards[:0],
        )
        self.source, self.log_density, self.versions = self.source[:0], np.empty((0, 0)), []

    def push(
        self,
        c: np.ndarray,
        t: np.ndarray,
        r: np.ndarray,
        capacity: int,
        version: ComponentVersion | None = None,
    ) -> None:
        """Append the rows (c, t, r) and keep the newest ``capacity``; ``version``: the component
        that drew them (then the densities of :meth:`importance` are kept; push every batch of a
        buffer with a version, or none)."""
        self._importance = None
        if version is not None:
            self._track(c, t, version)
        self.contexts = np.concatenate([self.contexts, c])[-capacity:]
        self.thetas = np.concatenate([self.thetas, t])[-capacity:]
        self.rewards = np.concatenate([self.rewards, r])[-capacity:]
        if version is not None:
            self._prune(capacity)

    def _track(self, c: np.ndarray, t: np.ndarray, version: ComponentVersion) -> None:
        """The log densities of the old rows under ``version`` and of the new rows under every
        kept version and ``version`` (a new last column)."""
        T = len(self.versions)
        new_rows = np.empty((c.shape[0], T + 1))
        for k, v in enumerate([*self.versions, version]):
            new_rows[:, k] = v.log_density(c, t)
        old_rows = np.concatenate(
            [
                self.log_density.reshape(self.n, T),
                version.log_density(self.contexts, self.thetas)[:, None],
            ],
            axis=1,
        )
        self.log_density = np.concatenate([old_rows, new_rows])
        self.source = np.concatenate([self.source, np.full(c.shape[0], T, dtype=np.intp)])
        self.versions = [*self.versions, version]

    def _prune(self, capacity: int) -> None:
        """Keep the newest ``capacity`` rows' densities and the versions they use (and the last)."""
        self.source, self.log_density, self.versions = used_sources(
            self.source[-capacity:], self.log_density[-capacity:], self.versions
        )

    def importance(self) -> np.ndarray:
        """The balance-heuristic weights of the rows, shape (n,), mean one (docs/algorithms.md §6):

            c_i = π_now(c_i, θ_i) / Σ_t (n_t/n) π_t(c_i, θ_i),

        π_now the version of the newest push (the component a step updates right after drawing
        new samples), n_t of the n rows drawn by version t; all ones for a buffer pushed without
        versions. Computed once per push; do not modify the array returned.
        """
        if self._importance is None:
            tracked = bool(self.versions) and self.n > 0
            self._importance = (
                balance_weights(self.log_density, self.source) if tracked else np.ones(self.n)
            )
            self._importance.flags.writeable = False
            self._ess = float(effective_sample_size(self._importance))
        return self._importance

    @property
    def ess(self) -> float:
        """Kish's effective sample size of :meth:`importance` (0 for an empty buffer)."""
        self.importance()
        return self._ess
