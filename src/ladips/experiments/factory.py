"""Build the task and the learner a configuration names, and check that they can be built.

Classes come from the registries (:mod:`ladips.experiments.registry`: registered names, entry
points, import paths), resolved when needed, so that a task or learner that is not part of this
installation only fails for the configurations that use it — with a clear message from
:func:`check_available`, before any work starts.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..learners.base import CurriculumLearner, Learner, chooses_contexts
from ..learners.curriculum import check_curriculum_task
from ..policy import GaussianMixturePolicy
from ..policy.local_experts import LocalExpertsPolicy
from ..tasks.protocol import ProvidesLocalExperts, Task
from .config import ConfigError, ExperimentConfig
from .registry import INITIAL_POLICIES, TASKS

__all__ = ["build_learner", "build_task", "check_available", "initial_policy"]


def build_task(config: ExperimentConfig) -> Task:
    """The task object of ``config`` (its class called with ``task_options``).

    Raises
    ------
    ConfigError
        If the object does not have the :class:`~ladips.tasks.protocol.Task` protocol's methods and
        attributes (``sample_contexts``, ``evaluate``, ``initial_policy``, ``dim_context``,
        ``dim_theta``).
    """
    task = config.task_entry.load()(**config.task_options)
    if not isinstance(task, Task):
        has = set(dir(task))
        needed = ("sample_contexts", "evaluate", "initial_policy", "dim_context", "dim_theta")
        missing = [name for name in needed if name not in has]
        raise ConfigError(
            f"task {config.task!r}: {type(task).__qualname__} is not a ladips task "
            f"(it lacks {', '.join(missing)}; see ladips.tasks.protocol.Task)"
        )
    return task


def _local_experts_task(config: ExperimentConfig, task: Task) -> ProvidesLocalExperts:
    """``task`` if it has SVSL's start (:class:`~ladips.tasks.protocol.ProvidesLocalExperts`),
    else a :class:`ConfigError` naming the task and the method."""
    if not isinstance(task, ProvidesLocalExperts):
        method = INITIAL_POLICIES["local_experts"]
        having = [
            name
            for name, entry in TASKS.items()
            if isinstance(entry.cls, type) and callable(getattr(entry.cls, method, None))
        ]
        raise ConfigError(
            f"task {config.task!r} ({type(task).__qualname__}) has no {method}(K, rng) and "
            f"component_start, which the learner {config.algorithm!r} needs for its initial "
            "LocalExpertsPolicy (ladips.tasks.protocol.ProvidesLocalExperts); registered tasks "
            f"that have them: {', '.join(having) or 'none'}"
        )
    return task


def initial_policy(
    config: ExperimentConfig, task: Task, rng: np.random.Generator
) -> GaussianMixturePolicy | LocalExpertsPolicy:
    """The policy a trial of ``config`` starts from: the task's ``initial_policy(K, rng)``, or
    ``initial_local_experts(K, rng)`` for a learner registered with ``policy="local_experts"``
    (SVSL).

    Raises
    ------
    ConfigError
        If the task lacks the method the learner needs (naming the task and the method).
    """
    K = config.budget.components
    if config.learner_entry.policy == "local_experts":
        return _local_experts_task(config, task).initial_local_experts(K, rng)
    return task.initial_policy(K, rng)


def build_learner(
    config: ExperimentConfig,
    policy: GaussianMixturePolicy | LocalExpertsPolicy,
    task: Task | None = None,
) -> Learner | CurriculumLearner:
    """The learner of ``config`` on the initial ``policy``: its class called with the resolved
    hyper-parameters and ``nonfinite``, and ``max_samples`` (every :class:`ladips.Learner` takes
    it) or, for a learner of a :class:`~ladips.policy.local_experts.LocalExpertsPolicy`,
    ``start=task.component_start``. A learner that chooses its contexts is checked against the
    task (:func:`~ladips.learners.curriculum.check_curriculum_task`: the task must declare
    ``context_bounds``); ``task`` defaults to the configuration's."""
    task = build_task(config) if task is None else task
    cls: Any = config.learner_entry.load()
    if config.learner_entry.policy == "local_experts":
        start = _local_experts_task(config, task).component_start
        learner = cls(policy, **config.params, start=start, nonfinite=config.nonfinite)
    else:
        learner = cls(
            policy,
            **config.params,
            max_samples=config.budget.max_samples,
            nonfinite=config.nonfinite,
        )
    if chooses_contexts(learner):
        check_curriculum_task(task, learner.policy)
    return learner


def check_available(config: ExperimentConfig) -> None:
    """Raise :class:`ConfigError` if the task or learner of ``config`` cannot be built here.

    Builds the task (from its options: the task's constructor checks their values), its initial
    policy with K = ``components`` (:func:`initial_policy`) and the learner on it — so that a check
    that needs the task or the policy (the learner's α ≤ ln K, a flat learner's K = 1, a task
    option's range, a curriculum learner's ``context_bounds``) refuses the configuration with the
    learner's or the task's own message before any trial starts.
    """
    try:
        task = build_task(config)
    except ConfigError:
        raise
    except (TypeError, ValueError) as err:
        raise ConfigError(f"task_options: {err}") from None
    try:
        policy = initial_policy(config, task, np.random.default_rng(0))
    except ConfigError:
        raise
    except (TypeError, ValueError) as err:
        raise ConfigError(f"components: {err}") from None
    try:
        build_learner(config, policy, task)
    except (TypeError, ValueError) as err:
        raise ConfigError(str(err)) from None
