"""What every learner of the package shares: ask/tell, hyper-parameters, the metrics schema and the
sample-reuse buffer (docs/algorithms.md §6, §8); the loop joining a learner and a task is
:func:`ladips.optimize` (:mod:`ladips.experiments.optimize`).

A learner holds a :class:`~ladips.policy.GaussianMixturePolicy` and updates it from rollouts:

>>> import numpy as np, ladips
>>> task = ladips.tasks.ContextualQuadratic()
>>> learner = ladips.ContextualMORE(task.initial_policy(1, np.random.default_rng(0)), xi=1.0, h=1.0)
>>> rng = np.random.default_rng(1)
>>> contexts = task.sample_contexts(100, rng)
>>> thetas = learner.ask(contexts, rng)
>>> metrics = learner.tell(contexts, thetas, task.evaluate(contexts, thetas))
>>> bool(metrics["kl"][0] <= 1.0 * (1 + 1e-3)), learner.xi
(True, 1.0)

**Writing a learner.** Subclass :class:`Learner`, give it a ``Params`` dataclass (a
:class:`~ladips.learners.params.HyperParameters` subclass: defaults, ranges and help of every
hyper-parameter) and implement :meth:`Learner.update`, which receives a :class:`Batch` and returns the
new policy and a metrics dict with at least the keys of :data:`CORE_METRICS`
(:func:`core_metrics` fills them from the old and new policies). Hyper-parameters are read-only
attributes after construction (``learner.xi``); build a new learner to change them.

**Sample reuse** (docs/algorithms.md §6, :mod:`ladips.learners.reuse`): with ``max_samples > 0``
an update also learns from the newest kept rollouts of earlier iterations, each sample weighted by
the balance heuristic c_i = π_now(θ_i|x_i) / Σ_t (n_t/n) π_t(θ_i|x_i), self-normalised to mean one
(``reuse_ess`` in the metrics is its effective sample size).

**Curriculum learners** choose their own training contexts (SVSL, :mod:`ladips.learners.svsl`).
Such a learner (:class:`CurriculumLearner`) has the class attribute ``chooses_contexts = True``;
``ask(rng, return_components=True)`` returns (contexts (n, dx), thetas (n, dθ), components (n,)) of
the size its own schedule needs (n may be 0), and ``tell(contexts, thetas, rewards)`` learns from the
rewards of exactly those rollouts. The task's ``sample_contexts`` stays the test distribution: a
curriculum learner runs only on a task that declares the contexts it accepts
(:class:`~ladips.tasks.protocol.DeclaresContextBounds`, checked by
:func:`~ladips.learners.curriculum.check_curriculum_task`). Its schedule fixes the length of a trial
(``schedule_length(params)``, and ``done`` once it is over); its per-component metrics are over the
K components of the current iteration, which may change between iterations.
:func:`chooses_contexts` tells the two kinds apart; :func:`ladips.optimize` and the experiment
runner run both (docs/extending.md, "A learner that chooses its contexts").

Rewards of magnitude above 1e100, or all below 1e-100 but not all zero, are refused
(``ValueError``): their standardisation would overflow or underflow. Non-finite rewards: by default ``tell`` raises ``ValueError`` naming the offending samples; with
``nonfinite="drop"`` those samples are dropped (their count is in ``metrics["dropped"]``).
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Callable
from typing import Any, ClassVar, Literal, Protocol, overload

import numpy as np
from threadpoolctl import ThreadpoolController

from .._math import normalised_exp
from .._validation import check_array
from ..policy import GaussianMixturePolicy
from ..policy.mixture import gating_kl_and_entropy
from .params import HyperParameters, param_specs
from .reuse import Batch, ReuseBuffer, auto_max_samples

__all__ = [
    "CORE_METRICS",
    "NONFINITE_CHOICES",
    "Batch",
    "CurriculumLearner",
    "InfeasibleGatingWarning",
    "Learner",
    "StarvationWarning",
    "check_core_metrics",
    "check_max_samples",
    "check_reward_scale",
    "chooses_contexts",
    "core_metrics",
    "watch_starvation",
]

_BLAS = ThreadpoolController()
_MAX_REWARD = 1e100
_MIN_REWARD = 1e-100
"""Rewards not all zero need a largest magnitude above this (their squares must not underflow)."""

CORE_METRICS: dict[str, str] = {
    "updated": "bool (K,): the component's parameters were changed by this update",
    "starved": "bool (K,): too little weight to fit; the component kept its parameters",
    "failed": "bool (K,): the update's dual or refit failed; the component kept its parameters",
    "kl": "float (K,): expected KL(π_j ‖ q_j) of the returned policy against the old one",
    "entropy": "float (K,): H(π_j) of the returned policy",
    "ess": "float (K,): effective sample size of the weights that decided starvation",
    "gating_kl": "float: mean KL of the returned gating against the old one",
    "gating_entropy": "float: mean entropy of the returned gating",
    "gating_failed": "bool: the gating update failed and kept the old gating",
    "n_samples": "int: samples the update learned from (new and kept)",
    "reuse_ess": "float: effective sample size of the importance weights c",
    "dropped": "int: samples dropped for non-finite rewards",
}
"""The keys every learner's ``tell`` returns, with their types and shapes (K = components)."""

_PER_COMPONENT = ("updated", "starved", "failed", "kl", "entropy", "ess")


class StarvationWarning(UserWarning):
    """Every component of a learner has been starved for several updates in a row."""


class InfeasibleGatingWarning(UserWarning):
    """The gating's entropy bound α was out of reach of a step inside its KL bound ε."""


def check_reward_scale(rewards: np.ndarray) -> None:
    """Raise ``ValueError`` for rewards whose standardisation would overflow or underflow: a
    magnitude above 1e100, or a largest magnitude below 1e-100 unless all are zero (non-finite
    rewards ignored: ``nonfinite`` decides about them)."""
    top = np.max(np.abs(rewards), initial=0.0, where=np.isfinite(rewards))
    if top > _MAX_REWARD or 0.0 < top < _MIN_REWARD:
        raise ValueError(
            f"rewards must have magnitudes below {_MAX_REWARD:g} and, unless all zero, a "
            f"largest magnitude above {_MIN_REWARD:g} (got {top:.3g}: their standardisation "
            "would overflow or underflow); rescale them (LaDiPS, HiREPS and MORE are invariant to "
            "the reward scale; SVSL's α and β are in reward units)"
        )


def watch_starvation(
    count: int, metrics: dict[str, Any], name: str, patience: int, stacklevel: int = 4
) -> int:
    """Updates in a row with every component starved, after the update of ``metrics``; warns
    (:class:`StarvationWarning`, naming the learner ``name``) when the count reaches ``patience``
    (``stacklevel`` as :func:`warnings.warn`'s, counted from this function)."""
    starved = np.asarray(metrics.get("starved", False), dtype=bool)
    count = count + 1 if starved.size and starved.all() else 0
    if count == patience:
        warnings.warn(
            f"{name}: every component has been starved for {patience} updates in a row "
            f"(ESS {np.round(metrics['ess'], 1)}, {metrics['n_samples']} samples): the policy "
            "only moves through its gating. Remedies: more rollouts per iteration, sample reuse "
            "(max_samples='auto' or a number), fewer components, or a lower min_ess.",
            StarvationWarning,
            stacklevel=stacklevel,
        )
    return count


def core_metrics(
    old: GaussianMixturePolicy,
    new: GaussianMixturePolicy,
    batch: Batch,
    *,
    starved: np.ndarray,
    failed: np.ndarray,
    ess: np.ndarray,
    gating_failed: bool = False,
    kl_weights: np.ndarray | None = None,
    log_gating: np.ndarray | None = None,
) -> dict[str, Any]:
    """The per-update part of :data:`CORE_METRICS`, from the old and the returned policy.

    Parameters
    ----------
    old, new : GaussianMixturePolicy
    batch : Batch
    starved, failed : bool arrays, shape (K,)
    ess : array, shape (K,)
    gating_failed : bool
    kl_weights : array, shape (n, K), optional
        Context weights of each component's expected KL (default: the old gating q(j|x_i)).
    log_gating : array, shape (n, K), optional
        log q(j|x_i) of the old gating on the batch's contexts, if the caller has it.
    """
    x = batch.contexts
    starved = np.asarray(starved, dtype=bool).copy()
    failed = np.asarray(failed, dtype=bool) & ~starved
    log_q = old.gating_log_probs(x) if log_gating is None else log_gating
    if kl_weights is None:
        kl_weights = normalised_exp(log_q, axis=0)
    gating_kl, gating_entropy = gating_kl_and_entropy(new.gating_log_probs(x), log_q)
    return {
        "updated": ~(starved | failed),
        "starved": starved,
        "failed": failed,
        "kl": new.component_kl(old, x, kl_weights),
        "entropy": new.component_entropy(),
        "ess": np.asarray(ess, dtype=float).copy(),
        "gating_kl": gating_kl,
        "gating_entropy": gating_entropy,
        "gating_failed": bool(gating_failed),
    }


def check_core_metrics(metrics: dict[str, Any], K: int) -> None:
    """Raise ``ValueError`` if a key of :data:`CORE_METRICS` is missing or has the wrong shape."""
    missing = [k for k in CORE_METRICS if k not in metrics]
    if missing:
        raise ValueError(f"metrics lack the core keys {missing}")
    for key in _PER_COMPONENT:
        if np.shape(metrics[key]) != (K,):
            raise ValueError(
                f"metrics[{key!r}] must have shape ({K},), got {np.shape(metrics[key])}"
            )
    for key in CORE_METRICS:
        if key not in _PER_COMPONENT and np.ndim(metrics[key]) != 0:
            raise ValueError(
                f"metrics[{key!r}] must be a scalar, got shape {np.shape(metrics[key])}"
            )
    both = np.asarray(metrics["updated"], bool) & (
        np.asarray(metrics["starved"], bool) | np.asarray(metrics["failed"], bool)
    )
    if np.any(both):
        raise ValueError("metrics: a component is both updated and starved or failed")


class CurriculumLearner(Protocol):
    """A learner that chooses its training contexts (see the module docstring; :class:`SVSL
    <ladips.learners.svsl.SVSL>`)."""

    chooses_contexts: ClassVar[bool]

    @property
    def policy(self) -> Any:
        """The current model (it samples ``sample(contexts, rng, components=)``)."""
        ...

    @property
    def done(self) -> bool:
        """The schedule is over."""
        ...

    @property
    def n_iterations(self) -> int:
        """Iterations of the whole schedule."""
        ...

    def ask(
        self, rng: np.random.Generator, *, return_components: bool = False
    ) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The next rollouts: contexts (n, dx), thetas (n, dθ) and, with ``return_components``,
        the component (n,) of each."""
        ...

    def tell(self, contexts: np.ndarray, thetas: np.ndarray, rewards: np.ndarray) -> dict[str, Any]:
        """Learn from the rewards (n,) of the last ``ask``'s rollouts; the metrics of
        :data:`CORE_METRICS` over the K components of this iteration, and the learner's own."""
        ...


def chooses_contexts(learner: object) -> bool:
    """Whether ``learner`` (an object or a class) is a curriculum learner: its class attribute
    ``chooses_contexts`` is true (a :class:`Learner` takes the task's contexts)."""
    return bool(getattr(learner, "chooses_contexts", False))


NONFINITE_CHOICES: tuple[str, ...] = ("raise", "drop")
"""The choices of ``nonfinite``: raise on a non-finite reward, or drop its sample."""


def check_max_samples(value: object, samples: int | None = None) -> int | Literal["auto"]:
    """The validated ``max_samples``: an integer ≥ 0 or ``"auto"``.

    Parameters
    ----------
    value : object
        The value to check (a string from a command line or a file is accepted: ``"auto"`` or the
        digits of an integer).
    samples : int, optional
        The rollouts per iteration, where known: a positive ``max_samples`` below it is refused
        (every update uses at least this iteration's samples).

    Raises
    ------
    ValueError
        Naming ``max_samples`` and the value.
    """
    if isinstance(value, str) and value.strip().lstrip("+").isdigit():
        value = int(value)
    if isinstance(value, str):
        if value != "auto":
            raise ValueError(f"max_samples must be an integer ≥ 0 or 'auto', got {value!r}")
        return "auto"
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer | float)
        or not np.isfinite(value)
        or int(value) != value
        or value < 0
    ):
        raise ValueError(f"max_samples must be an integer ≥ 0 or 'auto', got {value!r}")
    if samples is not None and 0 < value < samples:
        raise ValueError(
            f"max_samples must be 0 (no reuse), 'auto' or ≥ samples = {samples}, got {int(value)}"
        )
    return int(value)


class Learner:
    """Base class: ask/tell on a mixture policy, validated hyper-parameters, an optional reuse buffer.

    Parameters
    ----------
    policy : GaussianMixturePolicy
        The initial policy (not modified).
    params : Params, optional
        The hyper-parameters as one object (default: the class's ``Params()``); keyword arguments
        named like its fields override single values (``LaDiPS(policy, xi=0.5)``).
    max_samples : int or "auto"
        How many samples an update may use: this iteration's plus the newest kept ones, up to
        ``max_samples`` in all (an iteration with more new samples uses all of them and no kept
        ones). 0 keeps nothing; ``"auto"`` sizes the buffer at the first ``tell``
        (:func:`~ladips.learners.reuse.auto_max_samples`).
    nonfinite : {"raise", "drop"}
        What ``tell`` does with NaN or infinite rewards.
    **overrides
        Hyper-parameters by name.
    """

    Params: ClassVar[type[HyperParameters]] = HyperParameters
    chooses_contexts: ClassVar[bool] = False
    """A learner of this base class takes the task's contexts (see :func:`chooses_contexts`)."""
    STARVATION_PATIENCE: ClassVar[int] = 5
    """Updates in a row with every component starved before a :class:`StarvationWarning`."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        # the signature users and tools see: the Params fields as keyword arguments
        P = inspect.Parameter
        sig = [
            P("self", P.POSITIONAL_OR_KEYWORD),
            P("policy", P.POSITIONAL_OR_KEYWORD, annotation=GaussianMixturePolicy),
            P("params", P.POSITIONAL_OR_KEYWORD, default=None),
        ]
        sig += [
            P(spec.name, P.KEYWORD_ONLY, default=spec.default)
            for spec in param_specs(cls.Params).values()
        ]
        sig += [
            P("max_samples", P.KEYWORD_ONLY, default=0),
            P("nonfinite", P.KEYWORD_ONLY, default="raise"),
        ]
        if cls.__init__ is Learner.__init__:
            cls.__signature__ = inspect.Signature(sig)  # type: ignore[attr-defined]

    def __init__(
        self,
        policy: GaussianMixturePolicy,
        params: HyperParameters | None = None,
        *,
        max_samples: int | str = 0,
        nonfinite: str = "raise",
        **overrides: Any,
    ) -> None:
        if not isinstance(policy, GaussianMixturePolicy):
            raise ValueError(f"policy must be a GaussianMixturePolicy, got {type(policy).__name__}")
        if params is None:
            params = self.Params()
        elif type(params) is not self.Params:
            raise ValueError(
                f"params must be a {self.Params.__qualname__}, got {type(params).__name__}"
            )
        if nonfinite not in NONFINITE_CHOICES:
            raise ValueError(f"nonfinite must be one of {NONFINITE_CHOICES}, got {nonfinite!r}")
        object.__setattr__(self, "_params", params.replace(**overrides) if overrides else params)
        self._policy = policy
        self._max_samples = check_max_samples(max_samples)
        self._nonfinite = nonfinite
        self._buffer: ReuseBuffer | None = None
        self._all_starved = 0
        self.n_updates = 0
        self._check_params(policy)

    def _check_params(self, policy: GaussianMixturePolicy) -> None:
        """Checks of the hyper-parameters that need the policy (override; raise ``ValueError``)."""

    # ------------------------------------------------------------------ attributes

    def __getattr__(self, name: str) -> Any:
        # called only when normal lookup fails: the hyper-parameters read as attributes
        if name != "_params" and "_params" in self.__dict__:
            params = self.__dict__["_params"]
            if name in params.__dataclass_fields__:
                return getattr(params, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __setattr__(self, name: str, value: Any) -> None:
        if name in self.Params.__dataclass_fields__ or name in ("params", "max_samples"):
            raise AttributeError(
                f"{name} is a hyper-parameter of {type(self).__name__} and read-only; build a new "
                f"learner (e.g. type(learner)(learner.policy, learner.params.replace({name}=...)))"
            )
        object.__setattr__(self, name, value)

    @property
    def params(self) -> HyperParameters:
        """The hyper-parameters (a frozen ``Params`` object)."""
        return self._params

    @property
    def max_samples(self) -> int | str:
        """The reuse budget (``"auto"`` until the first ``tell`` sizes it)."""
        return self._buffer.capacity if self._buffer is not None else self._max_samples

    @property
    def nonfinite(self) -> str:
        return self._nonfinite

    @property
    def policy(self) -> GaussianMixturePolicy:
        """The current policy (a new object after every ``tell``)."""
        return self._policy

    # ------------------------------------------------------------------ ask / tell

    @overload
    def ask(
        self,
        contexts: np.ndarray,
        rng: np.random.Generator,
        *,
        return_components: Literal[False] = ...,
    ) -> np.ndarray: ...
    @overload
    def ask(
        self, contexts: np.ndarray, rng: np.random.Generator, *, return_components: Literal[True]
    ) -> tuple[np.ndarray, np.ndarray]: ...
    @overload
    def ask(
        self, contexts: np.ndarray, rng: np.random.Generator, *, return_components: bool = ...
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]: ...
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

    def tell(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        rewards: np.ndarray,
        components: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """Update the policy from rollouts of the current policy.

        Parameters
        ----------
        contexts : array, shape (n, dx)
        thetas : array, shape (n, dθ)
        rewards : array, shape (n,)
        components : int array, shape (n,), optional
            The sub-policy that drew each sample (``ask(..., return_components=True)``); required
            when the policy has more than one group of components.

        Returns
        -------
        metrics : dict
            At least the keys of :data:`CORE_METRICS`, plus the learner's own (its docstring).
        """
        policy = self._policy
        contexts, thetas, rewards, components, dropped = self._finite_rollouts(
            contexts, thetas, rewards, components
        )
        if self._buffer is None:
            capacity = self._max_samples
            if capacity == "auto":
                capacity = auto_max_samples(rewards.shape[0], policy)
            self._buffer = ReuseBuffer(int(capacity))
        batch, reuse_ess, remember = self._batch(contexts, thetas, rewards, components)
        with _BLAS.limit(limits=1, user_api="blas"):
            new_policy, metrics = self.update(batch)
        remember()
        self._policy = new_policy
        self.n_updates += 1
        metrics.update(n_samples=batch.n, reuse_ess=reuse_ess, dropped=dropped)
        self._watch_starvation(metrics)
        return metrics

    def _finite_rollouts(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        rewards: np.ndarray,
        components: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        """The validated rollouts of ``tell`` without those of non-finite reward (components −1
        where not given), and how many were dropped."""
        policy = self._policy
        contexts = policy.check_contexts(contexts)
        n = contexts.shape[0]
        thetas = policy.check_thetas(thetas, n)
        rewards = check_array(rewards, "rewards", (n,), finite=self._nonfinite == "raise")
        if components is None:
            policy.group_mask(None, n)  # raises for a grouped policy
            components = np.full(n, -1, dtype=np.intp)
        else:
            components = policy.check_components(components, n)
        check_reward_scale(rewards)
        keep = np.isfinite(rewards)
        dropped = int(n - keep.sum())
        contexts, thetas, rewards, components = (
            contexts[keep],
            thetas[keep],
            rewards[keep],
            components[keep],
        )
        if rewards.shape[0] == 0:
            raise ValueError("rewards: no finite reward to learn from")
        return contexts, thetas, rewards, components, dropped

    def update(self, batch: Batch) -> tuple[GaussianMixturePolicy, dict[str, Any]]:
        """Learn from ``batch``: return the new policy and the metrics (at least
        :data:`CORE_METRICS` but for ``n_samples``, ``reuse_ess`` and ``dropped``, which ``tell``
        adds). ``self.policy`` is the policy before the update; do not modify it."""
        raise NotImplementedError(f"{type(self).__name__} must implement update(batch)")

    # ------------------------------------------------------------------ reuse

    def _batch(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        rewards: np.ndarray,
        components: np.ndarray,
    ) -> tuple[Batch, float, Callable[[], None]]:
        """This iteration's samples plus the newest kept ones, with the weights c and their ESS."""
        assert self._buffer is not None
        if self._buffer.capacity == 0:
            n = rewards.shape[0]
            comp = None if np.any(components < 0) else components
            return Batch(contexts, thetas, rewards, np.ones(n), comp), float(n), lambda: None
        return self._buffer.batch(self._policy, contexts, thetas, rewards, components)

    def _watch_starvation(self, metrics: dict[str, Any]) -> None:
        """Warn once when every component has been starved for ``STARVATION_PATIENCE`` updates."""
        self._all_starved = watch_starvation(
            self._all_starved, metrics, type(self).__name__, self.STARVATION_PATIENCE
        )
