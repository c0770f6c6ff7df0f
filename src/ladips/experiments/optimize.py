"""The plain loop that joins a learner and a task: sample → evaluate → tell (docs/algorithms.md §6).

>>> import numpy as np, ladips
>>> task = ladips.tasks.ContextualQuadratic()
>>> learner = ladips.ContextualMORE(task.initial_policy(1, np.random.default_rng(0)))
>>> history = ladips.optimize(learner, task, 3, 100, np.random.default_rng(1))
>>> len(history), "mean_reward" in history[-1]
(3, True)

A learner that chooses its contexts (:func:`~ladips.learners.base.chooses_contexts`: SVSL) asks for
the rollouts of its schedule instead, so it takes no ``n_samples``; ``n_iterations=None`` runs it
to the end of its schedule:

>>> task = ladips.tasks.PlanarObstacle()
>>> rng = np.random.default_rng(0)
>>> svsl = ladips.learners.SVSL(task.initial_local_experts(1, rng), n_additions=0,
...                    iterations_per_component=3, weight_iterations=2)
>>> [m["n_rollouts"] for m in ladips.optimize(svsl, task, None, None, rng)]
[136, 86, 86, 136, 0]
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np

from .._validation import check_positive
from ..learners import Learner
from ..learners.base import CurriculumLearner, chooses_contexts
from ..learners.curriculum import check_curriculum_task
from ..tasks.protocol import Task

__all__ = ["learn_once", "optimize"]


def _check_count(value: Any, name: str) -> int:
    check_positive(value, name)
    if int(value) != value:
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return int(value)


def learn_once(
    learner: Learner | CurriculumLearner,
    task: Task,
    n_samples: int | None,
    rngs: tuple[np.random.Generator, np.random.Generator],
    mark: Callable[[str], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any], int]:
    """One round of rollouts and the update: the task's ``n_samples`` contexts and the learner's
    θ for them (a learner that chooses its contexts: the rollouts it asks for; ``n_samples``
    unused), their rewards, ``tell``.

    Parameters
    ----------
    rngs : (Generator, Generator)
        Drawing the task's contexts and the learner's samples (the same one twice is allowed).
    mark : callable, optional
        Called with ``"sampling"``, ``"evaluate"`` and ``"update"`` as each phase ends.

    Returns
    -------
    contexts : array, shape (n, dx)
    rewards : array, shape (n,)
    metrics : dict
        What ``tell`` returned.
    K : int
        The components the metrics are over (after the ask: a curriculum learner may add one).
    """
    context_rng, sampling_rng = rngs
    if chooses_contexts(learner):
        asked = cast(CurriculumLearner, learner).ask(sampling_rng, return_components=True)
        contexts, thetas, components = cast(tuple[np.ndarray, np.ndarray, np.ndarray], asked)
    else:
        contexts = task.sample_contexts(cast(int, n_samples), context_rng)
        thetas, components = cast(Learner, learner).ask(
            contexts, sampling_rng, return_components=True
        )
    if mark is not None:
        mark("sampling")
    rewards = task.evaluate(contexts, thetas, components=components)
    if mark is not None:
        mark("evaluate")
    K = learner.policy.n_components
    if chooses_contexts(learner):
        metrics = cast(CurriculumLearner, learner).tell(contexts, thetas, rewards)
    else:
        metrics = cast(Learner, learner).tell(contexts, thetas, rewards, components)
    if mark is not None:
        mark("update")
    return contexts, rewards, metrics, K


def optimize(
    learner: Learner | CurriculumLearner,
    task: Task,
    n_iterations: int | None,
    n_samples: int | None,
    rng: np.random.Generator,
    *,
    callback: Callable[[int, Any, dict[str, Any]], bool | None] | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Run ``n_iterations`` of sample → evaluate → tell on ``task``.

    ``task`` is any object with ``sample_contexts(n, rng)`` and ``evaluate(contexts, thetas,
    components)``; ``n_samples`` new rollouts per iteration; ``rng`` drives the contexts and the
    policy's samples. ``callback(iteration, learner, metrics)`` runs after every update, and
    returning ``True`` stops the loop (that iteration's metrics are kept); ``progress`` shows a
    tqdm bar.

    A learner that chooses its contexts (SVSL) draws its own contexts and batch sizes: then
    ``n_samples`` must be None, the task must declare ``context_bounds``
    (:func:`~ladips.learners.curriculum.check_curriculum_task`), and the loop also stops when the
    learner's schedule is done (``n_iterations=None``: only then).

    Returns
    -------
    history : list of dict
        The metrics of each iteration, with ``mean_reward`` of the rollouts added (NaN for an
        iteration without rollouts).
    """
    curriculum = chooses_contexts(learner)
    size: int | None = None
    if curriculum:
        if n_samples is not None:
            raise ValueError(
                f"n_samples must be None for {type(learner).__name__}, which chooses its contexts "
                f"and batch sizes, got {n_samples!r}"
            )
        check_curriculum_task(task, cast(CurriculumLearner, learner).policy)
        total = (
            cast(CurriculumLearner, learner).n_iterations
            if n_iterations is None
            else _check_count(n_iterations, "n_iterations")
        )
    else:
        total = _check_count(n_iterations, "n_iterations")
        size = _check_count(n_samples, "n_samples")
    history: list[dict[str, Any]] = []
    steps: Any = range(total)
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(steps, desc=type(learner).__name__, unit="it")
    for it in steps:
        if curriculum and cast(CurriculumLearner, learner).done:
            break
        _, rewards, metrics, _ = learn_once(learner, task, size, (rng, rng))
        metrics["mean_reward"] = float(np.mean(rewards)) if rewards.size else float("nan")
        history.append(metrics)
        if callback is not None and callback(it, learner, metrics):
            break
    return history
