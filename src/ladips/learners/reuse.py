"""The samples an update learns from (:class:`Batch`) and the sample-reuse buffer
(docs/algorithms.md §6).

With reuse, every sample of an update — kept or new — gets the importance weight of the *balance
heuristic* of multiple importance sampling (Veach & Guibas, 1995)

    c_i = π_now(θ_i|x_i) / Σ_t (n_t/n) π_t(θ_i|x_i),

the current policy's density over the mixture of the behaviour policies that drew the batch (n_t of
the batch's n samples drawn by policy t), self-normalised to mean one. The log densities of the kept
samples under the kept behaviour policies are cached (:class:`ReuseBuffer`), so an update evaluates
only the new samples under the old policies and all samples under the current one. With component
groups the densities run over the sample's group (docs/algorithms.md §1.2). The weights
(:func:`balance_weights`) and the dropping of behaviour policies that no kept sample comes from
(:func:`used_sources`) also serve SVSL's per-component buffers (:mod:`ladips.learners.curriculum`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from .._math import effective_sample_size, logsumexp
from ..policy import GaussianMixturePolicy
from ..policy.mixture import log_probs_of

__all__ = ["Batch", "ReuseBuffer", "auto_max_samples", "balance_weights", "used_sources"]

B = TypeVar("B")  # a behaviour policy: a mixture policy, or one component's version (SVSL)


def balance_weights(log_density: np.ndarray, source: np.ndarray) -> np.ndarray:
    """The balance-heuristic weights c_i = π_now(z_i) / Σ_t (n_t/n) π_t(z_i), mean one, shape (n,).

    Parameters
    ----------
    log_density : array, shape (n, T)
        log π_t(z_i) of every sample under every behaviour policy; the last column is π_now.
    source : int array, shape (n,)
        The column of the policy that drew each sample (n_t samples in column t; π_now may have
        drawn none).
    """
    counts = np.bincount(source, minlength=log_density.shape[1])
    log_share = np.full(counts.shape, -np.inf)
    np.log(counts / source.shape[0], out=log_share, where=counts > 0)
    log_c = log_density[:, -1] - logsumexp(log_density + log_share, axis=1)
    c = np.exp(log_c - log_c.max())
    return c / c.mean()


def used_sources(
    source: np.ndarray, log_density: np.ndarray, behaviours: list[B]
) -> tuple[np.ndarray, np.ndarray, list[B]]:
    """``source``, the columns of ``log_density`` and ``behaviours`` without the behaviour
    policies that drew none of the samples (the last, π_now, always kept), renumbered."""
    cols = np.union1d(source, [len(behaviours) - 1])
    return np.searchsorted(cols, source), log_density[:, cols], [behaviours[k] for k in cols]


@dataclass(frozen=True)
class Batch:
    """The samples an update learns from (this iteration's plus the kept ones).

    Attributes
    ----------
    contexts : array, shape (n, dx)
    thetas : array, shape (n, dθ)
    rewards : array, shape (n,)
    importance : array, shape (n,)
        Self-normalised importance weights c_i (mean one; all ones without reuse).
    components : int array, shape (n,), or None
        The sub-policy that drew each sample; ``None`` if the caller did not say (possible only for
        a policy with one group).
    log_gating, log_components : arrays, shape (n, K), or None
        log q(j|x_i) and log q(θ_i|x_i, j) (every component, no group mask) of the policy q being
        updated, where the batch's maker has computed them (the reuse buffer), else None.
    """

    contexts: np.ndarray
    thetas: np.ndarray
    rewards: np.ndarray
    importance: np.ndarray
    components: np.ndarray | None = None
    log_gating: np.ndarray | None = None
    log_components: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.rewards.shape[0]

    def gating_log_probs(self, policy: GaussianMixturePolicy) -> np.ndarray:
        """log q(j|x_i), shape (n, K), of ``policy``, the policy being updated (``log_gating``
        where the batch holds it)."""
        if self.log_gating is None:
            return policy.gating_log_probs(self.contexts)
        return self.log_gating

    def component_log_probs(self, policy: GaussianMixturePolicy) -> np.ndarray:
        """log q(θ_i|x_i, j), shape (n, K), of ``policy``, the policy being updated
        (``log_components`` where the batch holds it)."""
        if self.log_components is None:
            return policy.component_log_probs(self.contexts, self.thetas)
        return self.log_components


def auto_max_samples(n: int, policy: GaussianMixturePolicy) -> int:
    """The reuse buffer ``max_samples="auto"`` chooses for batches of ``n`` samples.

    No reuse when a batch alone gives every component enough samples for its model
    (n ≥ 10 K (dθ + dx + 1)); otherwise a buffer of 10 K (dθ + dx + 1) samples, at most 20 batches
    (docs/algorithms.md §7 has the measurements behind it).
    """
    need = 10 * policy.n_components * (policy.dim_theta + policy.dim_context + 1)
    return 0 if n >= need else int(min(need, 20 * n))


class ReuseBuffer:
    """Kept samples, their sources and the cached log densities of their behaviour policies.

    Parameters
    ----------
    capacity : int
        Samples an update may use, new ones included (``max_samples``).

    Notes
    -----
    ``log_density[i, t]`` = log π_t(θ_i|x_i) (over sample i's group) for the kept behaviour policies
    ``policies[t]``; ``source[i]`` is the column of the policy that drew sample i. A policy whose
    samples have all left the buffer is dropped.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        # the kept samples, None until the first remember()
        self.contexts: np.ndarray | None = None
        self.thetas: np.ndarray | None = None
        self.rewards: np.ndarray | None = None
        self.components: np.ndarray | None = None
        self.source = np.empty(0, dtype=np.intp)
        self.log_density = np.empty((0, 0))
        self.policies: list[GaussianMixturePolicy] = []

    @property
    def size(self) -> int:
        return self.source.shape[0]

    def _newest(
        self, m: int
    ) -> tuple[
        np.ndarray,
        np.ndarray,
        list[GaussianMixturePolicy],
        tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    ]:
        """The newest ``m`` kept samples: their sources (columns of the policies still used), cached
        log densities, those policies, and (contexts, thetas, rewards, components)."""
        assert self.contexts is not None and self.thetas is not None
        assert self.rewards is not None and self.components is not None
        take = slice(self.size - m, self.size)
        src = self.source[take]
        used = np.unique(src)
        old_logd = self.log_density[take][:, used]
        kept = (self.contexts[take], self.thetas[take], self.rewards[take], self.components[take])
        return np.searchsorted(used, src), old_logd, [self.policies[t] for t in used], kept

    def batch(
        self,
        policy: GaussianMixturePolicy,
        contexts: np.ndarray,
        thetas: np.ndarray,
        rewards: np.ndarray,
        components: np.ndarray,
    ) -> tuple[Batch, float, Callable[[], None]]:
        """The update's batch (the newest kept samples and the new ones drawn by ``policy``).

        Returns the batch with the balance-heuristic weights c, their ESS, and a function that
        stores the batch's newest ``capacity`` samples (call it after a successful update).
        """
        n = rewards.shape[0]
        m = min(max(self.capacity - n, 0), self.size)
        if self.size:
            src, old_logd, old_policies, kept = self._newest(m)
        else:
            src, old_logd, old_policies = np.empty(0, np.intp), np.empty((0, 0)), []
            kept = (contexts[:0], thetas[:0], rewards[:0], components[:0])
        x = np.concatenate([kept[0], contexts])
        t = np.concatenate([kept[1], thetas])
        r = np.concatenate([kept[2], rewards])
        comp = np.concatenate([kept[3], components])
        T = len(old_policies)
        logd = np.empty((m + n, T + 1))
        logd[:m, :T] = old_logd
        if T:  # the ≤ 20 behaviour policies' components evaluated together
            groups = components if policy.n_groups > 1 else None
            logd[m:, :T] = log_probs_of(old_policies, contexts, thetas, groups)
        # the current policy's densities of the batch: kept for the update, which needs them too
        log_gating, log_components = policy.gating_log_probs(x), policy.component_log_probs(x, t)
        logd[:, T] = _group_log_prob(policy, x, t, comp, (log_gating, log_components))
        source = np.concatenate([src, np.full(n, T, dtype=np.intp)])
        c = balance_weights(logd, source)
        batch = Batch(x, t, r, c, None if np.any(comp < 0) else comp, log_gating, log_components)

        def remember() -> None:
            keep = slice(max(m + n - self.capacity, 0), m + n)
            self.contexts, self.thetas, self.rewards = x[keep], t[keep], r[keep]
            self.components = comp[keep]
            self.source, self.log_density, self.policies = used_sources(
                source[keep], logd[keep], [*old_policies, policy]
            )

        return batch, float(effective_sample_size(c)), remember


def _group_log_prob(
    policy: GaussianMixturePolicy,
    x: np.ndarray,
    t: np.ndarray,
    comp: np.ndarray,
    densities: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """log π(θ|x) over each sample's group (the plain mixture density with one group);
    ``densities``: the policy's gating and component log densities (n, K) of (x, t), if known
    (then as :meth:`~ladips.policy.GaussianMixturePolicy.log_prob` computes it from them)."""
    groups = comp if policy.n_groups > 1 else None
    if densities is None:
        return policy.log_prob(x, t, groups)
    joint = densities[0] + densities[1]
    mask = policy.group_mask(groups, joint.shape[0])
    return logsumexp(joint if mask is None else np.where(mask, joint, -np.inf), axis=1)
