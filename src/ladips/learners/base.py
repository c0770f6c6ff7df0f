"""What every learner of the package shares: ask/tell, the sample-reuse buffer, and the loop.

A learner holds a :class:`~ladips.policy.GaussianMixturePolicy` and updates it from rollouts:

>>> import numpy as np, ladips
>>> task = ladips.tasks.ContextualQuadratic()
>>> learner = ladips.ContextualMORE(task.initial_policy(1, np.random.default_rng(0)), xi=1.0, h=1.0)
>>> rng = np.random.default_rng(1)
>>> contexts = task.sample_contexts(100, rng)
>>> thetas = learner.ask(contexts, rng)
>>> metrics = learner.tell(contexts, thetas, task.evaluate(contexts, thetas))
>>> bool(metrics["sub_kl"][0] <= 1.0 * (1 + 1e-3))
True

Sample reuse (SPEC §2.3): a learner built with ``max_samples > 0`` keeps the newest ``max_samples``
rollouts of earlier iterations together with the log density of the policy that drew them; at each
update a kept sample has the importance weight c_i = π_now(θ_i|x_i) / π_behaviour(θ_i|x_i),
self-normalised to mean one, and the metrics report the effective sample size (Σc)²/Σc².
Samples of the current iteration have c = 1.

Non-finite rewards: by default ``tell`` raises ``ValueError`` naming the offending samples; with
``nonfinite="drop"`` those samples are dropped (their count is in ``metrics["dropped"]``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from threadpoolctl import ThreadpoolController

from .._validation import check_array, check_positive
from ..policy import GaussianMixturePolicy

__all__ = ["Batch", "Learner", "Task", "optimize"]

_BLAS = ThreadpoolController()
_MAX_REWARD = 1e100


class Task(Protocol):
    """What :func:`optimize` needs of a task (SPEC §4)."""

    def sample_contexts(self, n: int, rng: np.random.Generator) -> np.ndarray: ...

    def evaluate(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray | None = None
    ) -> np.ndarray: ...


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
    """

    contexts: np.ndarray
    thetas: np.ndarray
    rewards: np.ndarray
    importance: np.ndarray

    @property
    def n(self) -> int:
        return self.rewards.shape[0]


class Learner:
    """Base class: ask/tell on a mixture policy with an optional reuse buffer.

    Parameters
    ----------
    policy : GaussianMixturePolicy
        The initial policy (not modified).
    max_samples : int
        How many samples an update may use: this iteration's plus the newest kept ones, up to
        ``max_samples`` in all (the paper's table tennis: 50 new per iteration, ``max_samples=1000``).
        An iteration that brings more than ``max_samples`` new samples uses all of them and no kept
        ones. 0 (default) keeps nothing.
    nonfinite : {"raise", "drop"}
        What ``tell`` does with NaN or infinite rewards.
    min_ess : float, optional
        A component (option) whose weights have a smaller effective sample size is *starved*: it
        keeps its parameters. Default dθ + dx + 1, the fewest samples a linear-Gaussian fit needs.
    """

    def __init__(
        self,
        policy: GaussianMixturePolicy,
        *,
        max_samples: int = 0,
        nonfinite: str = "raise",
        min_ess: float | None = None,
    ) -> None:
        if not isinstance(policy, GaussianMixturePolicy):
            raise ValueError(f"policy must be a GaussianMixturePolicy, got {type(policy).__name__}")
        if (
            not isinstance(max_samples, int | np.integer | float)
            or not np.isfinite(max_samples)
            or int(max_samples) != max_samples
            or max_samples < 0
        ):
            raise ValueError(f"max_samples must be an integer ≥ 0, got {max_samples!r}")
        if nonfinite not in ("raise", "drop"):
            raise ValueError(f"nonfinite must be 'raise' or 'drop', got {nonfinite!r}")
        self._policy = policy
        default_ess = policy.dim_theta + policy.dim_context + 1
        self.min_ess = (
            float(default_ess)
            if min_ess is None
            else check_positive(min_ess, "min_ess", allow_zero=True)
        )
        self.max_samples = int(max_samples)
        self.nonfinite = nonfinite
        d, dx = policy.dim_theta, policy.dim_context
        self._kept = (np.empty((0, dx)), np.empty((0, d)), np.empty(0), np.empty(0))
        self.n_updates = 0

    @property
    def policy(self) -> GaussianMixturePolicy:
        """The current policy (a new object after every ``tell``)."""
        return self._policy

    # ------------------------------------------------------------------ ask / tell

    def ask(
        self, contexts: np.ndarray, rng: np.random.Generator, *, return_components: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Sample one parameter vector per context from the current policy.

        Returns
        -------
        thetas : array, shape (n, dθ)
        components : int array, shape (n,)
            Only with ``return_components=True``: the sub-policy that drew each sample.
        """
        thetas, components = self._policy.sample(contexts, rng)
        return (thetas, components) if return_components else thetas

    def tell(self, contexts: np.ndarray, thetas: np.ndarray, rewards: np.ndarray) -> dict[str, Any]:
        """Update the policy from rollouts of the current policy.

        Parameters
        ----------
        contexts : array, shape (n, dx)
        thetas : array, shape (n, dθ)
        rewards : array, shape (n,)

        Returns
        -------
        metrics : dict
            Per-layer KL, entropy, multipliers, failures and effective sample sizes (see the
            learner's docstring).
        """
        contexts = self._policy.check_contexts(contexts)
        n = contexts.shape[0]
        thetas = self._policy.check_thetas(thetas, n)
        rewards = check_array(rewards, "rewards", (n,), finite=self.nonfinite == "raise")
        if np.nanmax(np.abs(rewards), initial=0.0) > _MAX_REWARD:
            raise ValueError(
                f"rewards must have magnitudes below {_MAX_REWARD:g} (their standardisation would "
                "overflow); rescale them — every learner is invariant to the reward scale"
            )
        keep = np.isfinite(rewards)
        dropped = int(n - keep.sum())
        contexts, thetas, rewards = contexts[keep], thetas[keep], rewards[keep]
        if rewards.shape[0] == 0:
            raise ValueError("rewards: no finite reward to learn from")
        batch, log_behaviour, reuse_ess = self._batch(contexts, thetas, rewards)
        with _BLAS.limit(limits=1, user_api="blas"):
            new_policy, metrics = self._update(batch)
        self._remember(batch, log_behaviour)
        self._policy = new_policy
        self.n_updates += 1
        metrics.update(n_samples=batch.n, reuse_ess=reuse_ess, dropped=dropped)
        return metrics

    def _update(self, batch: Batch) -> tuple[GaussianMixturePolicy, dict[str, Any]]:
        raise NotImplementedError

    # ------------------------------------------------------------------ reuse

    def _batch(
        self, contexts: np.ndarray, thetas: np.ndarray, rewards: np.ndarray
    ) -> tuple[Batch, np.ndarray | None, float]:
        """This iteration's samples plus the newest kept ones.

        Returns the batch (with the importance weights c), the log density of the policy that drew
        each sample (``None`` without reuse), and the effective sample size of c.
        """
        n = rewards.shape[0]
        if self.max_samples == 0:
            return Batch(contexts, thetas, rewards, np.ones(n)), None, float(n)
        kx, kt, kr, klog = self._kept
        take = slice(kr.shape[0] - min(max(self.max_samples - n, 0), kr.shape[0]), kr.shape[0])
        x = np.concatenate([kx[take], contexts])
        t = np.concatenate([kt[take], thetas])
        r = np.concatenate([kr[take], rewards])
        log_now = self._policy.log_prob(x, t)
        log_behaviour = np.concatenate([klog[take], log_now[x.shape[0] - n :]])
        log_c = log_now - log_behaviour
        c = np.exp(log_c - log_c.max())
        c /= c.mean()
        return Batch(x, t, r, c), log_behaviour, float(c.sum() ** 2 / np.sum(c**2))

    def _remember(self, batch: Batch, log_behaviour: np.ndarray | None) -> None:
        """Keep the newest ``max_samples`` samples of the batch for the next updates."""
        if log_behaviour is not None:
            m = self.max_samples
            self._kept = (
                batch.contexts[-m:],
                batch.thetas[-m:],
                batch.rewards[-m:],
                log_behaviour[-m:],
            )


def optimize(
    learner: Learner,
    task: Task,
    n_iterations: int,
    n_samples: int,
    rng: np.random.Generator,
    *,
    callback: Callable[[int, Learner, dict[str, Any]], bool | None] | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Run ``n_iterations`` of sample → evaluate → tell on ``task``.

    Parameters
    ----------
    learner : Learner
    task : object with ``sample_contexts(n, rng)`` and ``evaluate(contexts, thetas, components)``
    n_iterations : int
    n_samples : int
        New rollouts per iteration.
    rng : numpy.random.Generator
        Drives the contexts and the policy's samples.
    callback : callable, optional
        ``callback(iteration, learner, metrics)`` after every update; returning ``True`` stops the
        loop (the metrics of that iteration are kept).
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    history : list of dict
        The metrics of each iteration, with ``mean_reward`` of the rollouts added.
    """
    for name, value in (("n_iterations", n_iterations), ("n_samples", n_samples)):
        check_positive(value, name)
        if int(value) != value:
            raise ValueError(f"{name} must be an integer, got {value!r}")
    history: list[dict[str, Any]] = []
    steps = range(int(n_iterations))
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(steps, desc=type(learner).__name__, unit="it")
    for it in steps:
        contexts = task.sample_contexts(int(n_samples), rng)
        thetas, components = learner.ask(contexts, rng, return_components=True)
        rewards = task.evaluate(contexts, thetas, components=components)
        metrics = learner.tell(contexts, thetas, rewards)
        metrics["mean_reward"] = float(np.mean(rewards))
        history.append(metrics)
        if callback is not None and callback(it, learner, metrics):
            break
    return history
