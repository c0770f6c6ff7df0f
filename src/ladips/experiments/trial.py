"""One trial: a pure function of (configuration, trial index) → results, as a restorable state machine.

Seeds (docs/experiments.md): the experiment's ``numpy.random.SeedSequence(config.seed)`` is spawned per trial —
trial i gets ``SeedSequence(seed, spawn_key=(i,))``, the i-th child, whatever the order or the process
it runs in — and each trial's sequence is spawned per purpose into four independent generators:

* ``contexts``   — the contexts of the learning rollouts,
* ``sampling``   — the policy's samples of the learning rollouts,
* ``init``       — the initial policy,
* ``evaluation`` — the evaluation rollouts (curves and metrics), separate from the learning samples
  and not counted in the learning budget.

What a trial records comes from public interfaces only: the learner's core metrics
(:data:`ladips.learners.CORE_METRICS`: ``updated``, ``starved``, ``failed`` per component, checked
by :func:`~ladips.learners.base.check_core_metrics` every iteration), the policy's activity
(:meth:`~ladips.policy.GaussianMixturePolicy.active`, threshold :data:`ladips.policy.ACTIVE_THRESHOLD`)
and the task's optional protocols (:mod:`ladips.tasks.protocol`), checked with ``isinstance``:
:class:`~ladips.tasks.protocol.EvaluatesSubpolicies` for the per-sub-policy evaluation,
:class:`~ladips.tasks.protocol.DrawsScene` for the trajectory figure,
:class:`~ladips.tasks.protocol.ReportsSummary` for the results table's task columns and
:class:`~ladips.tasks.protocol.DeclaresRewardAxis` for the figures' reward axis.

**Learners that choose their contexts** (:func:`~ladips.learners.base.chooses_contexts`: SVSL) are
run by the same loop: each iteration asks the learner for the rollouts its schedule needs
(``ask(sampling rng, return_components=True)`` → contexts, θ, components; the ``contexts`` generator
is unused), the task evaluates them and ``tell`` learns from their rewards. The trial lasts the
learner's schedule (the configuration's ``iterations``), ``rollouts`` records the cumulative rollouts
after every iteration (the batch varies), and the gating statistics (``gating_mean``, ``active``,
``gating_entropy``) are over :data:`GATING_CONTEXTS` contexts of the task's test distribution at the
evaluated iterations (the learner's own contexts cover only the components it trains).
Per-component arrays whose K changes between iterations are padded with NaN to the largest K
(:class:`MetricsLog`); a component's index is its position in that iteration's policy.

**Evaluation** every ``eval_every`` iterations and after the last (``config.eval_every``, default 1):
:func:`evaluate_policy` (``sub_reward`` and the task's own per-sub-policy metrics) and, for a task
with :class:`~ladips.tasks.protocol.MeasuresTestPerformance`, the policy as it plays on the test
distribution (``test_<name>``: obstacle reacher ``test_reward``, ``test_success``,
``test_collision``); the other rows of these arrays are NaN. Evaluated iterations draw from the
``evaluation`` generator only, so ``eval_every = 1`` gives the results of before it existed.

The loop is written as a :class:`TrialState` (learner with its reuse buffer, every generator, the
metrics so far, the iteration) advanced by :func:`step`; the state pickles exactly, so a trial can be
checkpointed after any iteration and resumed bit for bit (:mod:`ladips.experiments.checkpoint`).

>>> from ladips.experiments import ExperimentConfig
>>> config = ExperimentConfig(task="quadratic", algorithm="ladips", components=2, iterations=3,
...                           samples=40, trials=1)
>>> result = run_trial(config, 0)
>>> result.arrays["mean_reward"].shape, result.arrays["sub_reward"].shape
((3,), (3, 2))
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..learners.base import CurriculumLearner, Learner, check_core_metrics, chooses_contexts
from ..policy import ACTIVE_THRESHOLD, GaussianMixturePolicy
from ..policy.local_experts import LocalExpertsPolicy, as_mixture
from ..tasks.protocol import (
    REWARD_AXES,
    DeclaresRewardAxis,
    DrawsScene,
    EvaluatesSubpolicies,
    MeasuresTestPerformance,
    ReportsSummary,
    SummaryMetric,
    Task,
)
from .config import ExperimentConfig
from .executor import single_threaded
from .factory import build_learner, build_task, initial_policy
from .optimize import learn_once

__all__ = [
    "ACTIVE_THRESHOLD",
    "GATING_CONTEXTS",
    "PHASES",
    "PURPOSES",
    "MetricsLog",
    "TrialResult",
    "TrialState",
    "evaluate_policy",
    "finish",
    "run_trial",
    "start_trial",
    "step",
    "trial_seeds",
]

PURPOSES = ("contexts", "sampling", "init", "evaluation")
"""The purposes each trial's seed sequence is spawned into, in spawn order."""

GATING_CONTEXTS = 1000
"""Test contexts of the gating statistics of a learner that chooses its contexts."""


def trial_seeds(seed: int, index: int) -> dict[str, np.random.SeedSequence]:
    """The per-purpose seed sequences of trial ``index`` of an experiment seeded with ``seed``.

    ``SeedSequence(seed, spawn_key=(index,))`` equals ``SeedSequence(seed).spawn(n)[index]``, so a
    trial's numbers do not depend on how many trials there are or in which order they run.
    """
    trial = np.random.SeedSequence(seed, spawn_key=(int(index),))
    return dict(zip(PURPOSES, trial.spawn(len(PURPOSES)), strict=True))


class MetricsLog:
    """Per-iteration records (dicts of scalars and arrays) stacked into arrays on demand.

    A key missing in some iterations is filled with NaN there. Arrays whose first axis changes
    between iterations (per-component metrics of a learner whose K changes) are padded with NaN to
    the largest length (as floats); values that are not numeric, or whose shape changes otherwise,
    are left out of :meth:`arrays`.
    """

    def __init__(self) -> None:
        self.records: list[dict[str, np.ndarray]] = []

    def __len__(self) -> int:
        return len(self.records)

    def append(self, record: dict[str, Any]) -> None:
        """Add one iteration's record (numeric values only are kept)."""
        clean = {}
        for key, value in record.items():
            arr = np.asarray(value)
            if arr.dtype.kind in "biuf":
                clean[key] = arr.copy()
        self.records.append(clean)

    def arrays(self) -> dict[str, np.ndarray]:
        """key -> array of shape (iterations, *value shape)."""
        keys: dict[str, None] = {}
        for record in self.records:
            keys.update(dict.fromkeys(record))
        out = {}
        for key in keys:
            values = [r.get(key) for r in self.records]
            present = [v for v in values if v is not None]
            shape = present[0].shape
            if any(v.shape != shape for v in present):
                if not all(v.ndim >= 1 and v.shape[1:] == shape[1:] for v in present):
                    continue
                shape = (max(v.shape[0] for v in present), *shape[1:])
                values = [None if v is None else _pad(v, shape[0]) for v in values]
                present = [v for v in values if v is not None]
            if len(present) == len(values):
                out[key] = np.stack(present)
            else:
                filler = np.full(shape, np.nan)
                out[key] = np.stack([filler if v is None else v.astype(float) for v in values])
        return out


def _pad(value: np.ndarray, length: int) -> np.ndarray:
    """``value`` as floats, padded with NaN along its first axis to ``length``."""
    out = np.full((length, *value.shape[1:]), np.nan)
    out[: value.shape[0]] = value
    return out


@dataclass
class TrialState:
    """Everything a trial needs to continue: restore it and :func:`step` gives the same numbers.

    Attributes
    ----------
    config : ExperimentConfig
    index : int
        Trial index.
    learner : Learner or CurriculumLearner
        Holds the current policy and any reuse buffer (a curriculum learner: its samples).
    rngs : dict of str -> numpy.random.Generator
        One generator per purpose (:data:`PURPOSES`).
    log : MetricsLog
        Metrics of the iterations done so far.
    wall_time : list of float
        Seconds per iteration (learning and evaluation); not part of the reproducible results.
    iteration : int
        Number of iterations done.
    """

    config: ExperimentConfig
    index: int
    learner: Learner | CurriculumLearner
    rngs: dict[str, np.random.Generator]
    log: MetricsLog = field(default_factory=MetricsLog)
    wall_time: list[float] = field(default_factory=list)
    iteration: int = 0

    @property
    def done(self) -> bool:
        """Whether all iterations of the configuration are done."""
        return self.iteration >= self.config.budget.iterations


@dataclass
class TrialResult:
    """The reproducible arrays of a finished trial and its wall times.

    Attributes
    ----------
    config : ExperimentConfig
    index : int
    arrays : dict of str -> array
        Per-iteration metrics (first axis: iteration), ``tell_*`` the learner's own metrics, and the
        final policy (``policy_A``, ``policy_cov``, ``policy_rho``, ``policy_groups``),
        ``best_reward`` (the best-sub-policy curve), ``best_component``, ``final_active`` and, for
        tasks that draw a scene (:class:`~ladips.tasks.protocol.DrawsScene`), ``trajectories``
        (K, T, 2) — a path per sub-policy — with ``scene_outline`` (M, 2), ``scene_targets``
        (P, 2), ``scene_target_radius`` and, if the task gives them, ``scene_poses`` (K, F, M, 2)
        for the picture; for tasks that report a summary
        (:class:`~ladips.tasks.protocol.ReportsSummary`), ``summary_<name>`` (scalar) per metric.
    wall_time : array, shape (iterations,)
    presentation : dict
        How the results are shown, stored in ``result.json`` (not in the reproducible arrays):
        ``reward_axis`` (:data:`~ladips.tasks.protocol.REWARD_AXES`), ``summary`` (a list of
        ``{"name", "label", "format"}`` in the task's order) and ``scene_unit``.
    """

    config: ExperimentConfig
    index: int
    arrays: dict[str, np.ndarray]
    wall_time: np.ndarray
    presentation: dict[str, Any] = field(default_factory=dict)


def start_trial(config: ExperimentConfig, index: int, task: Task | None = None) -> TrialState:
    """The state before the first iteration of trial ``index``."""
    if not int(index) >= 0:
        raise ValueError(f"index must be ≥ 0, got {index}")
    task = build_task(config) if task is None else task
    rngs = {
        name: np.random.default_rng(seq) for name, seq in trial_seeds(config.seed, index).items()
    }
    policy = initial_policy(config, task, rngs["init"])
    return TrialState(
        config=config, index=int(index), learner=build_learner(config, policy, task), rngs=rngs
    )


def _per_iteration(value: Any, K: int) -> np.ndarray | None:
    """``value`` as an array if it is numeric and a scalar, (K,) or (K, m); else None."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        return None
    if arr.ndim == 0 or (arr.ndim in (1, 2) and arr.shape[0] == K):
        return arr
    return None


def evaluate_policy(
    task: Task,
    policy: GaussianMixturePolicy | LocalExpertsPolicy,
    rng: np.random.Generator,
    n_per_component: int,
) -> dict[str, Any]:
    """Evaluation rollouts of every sub-policy: ``sub_reward`` (K,) and the task's own evaluation
    metrics.

    A task with :class:`~ladips.tasks.protocol.EvaluatesSubpolicies` evaluates them itself: its
    ``reward`` becomes ``sub_reward`` and every other numeric entry that is a scalar or of shape
    (K,) or (K, m) is recorded under its own name (reaching: ``diversity``, ``point_distance``,
    ``diverged``). Any other task: ``n_per_component`` contexts per sub-policy — from the task's
    test distribution, or for a :class:`~ladips.policy.local_experts.LocalExpertsPolicy` from the
    component's own context distribution π(c|o), the region it learns for — samples from that
    sub-policy, rewards averaged per sub-policy.
    """
    K = policy.n_components
    if isinstance(task, EvaluatesSubpolicies):
        mixture = as_mixture(policy)
        out = task.evaluate_subpolicies(mixture, rng, n_per_component=n_per_component)
        result = {"sub_reward": np.asarray(out["reward"], dtype=float)}
        for key, value in out.items():
            arr = None if key == "reward" else _per_iteration(value, K)
            if arr is not None:
                result[key] = arr
        return result
    components = np.repeat(np.arange(K), n_per_component)
    if isinstance(policy, LocalExpertsPolicy):
        contexts, _ = policy.sample_contexts(components.shape[0], rng, components=components)
    else:
        contexts = task.sample_contexts(components.shape[0], rng)
    thetas, _ = policy.sample(contexts, rng, components=components)
    rewards = task.evaluate(contexts, thetas, components=components)
    return {"sub_reward": rewards.reshape(K, n_per_component).mean(axis=1)}


PHASES = ("sampling", "evaluate", "update", "evaluation")
"""The phases of an iteration whose seconds :func:`step` reports in its ``timing`` argument."""


class _Phases:
    """Seconds since the previous mark, into ``timing`` (nothing without one)."""

    def __init__(self, start: float, timing: dict[str, float] | None) -> None:
        self._last, self._timing = start, timing

    def mark(self, phase: str) -> None:
        if self._timing is not None:
            now = time.perf_counter()
            self._timing[phase] = now - self._last
            self._last = now


def _gating(
    policy: GaussianMixturePolicy | LocalExpertsPolicy, contexts: np.ndarray
) -> dict[str, Any]:
    """The gating statistics over ``contexts`` (a local mixture of experts: of its softmax form,
    :meth:`~ladips.policy.local_experts.LocalExpertsPolicy.as_mixture`)."""
    if isinstance(policy, LocalExpertsPolicy):
        policy = policy.as_mixture()
    return {
        "gating_mean": policy.gating_probs(contexts).mean(axis=0),
        "active": int(np.sum(policy.active(contexts))),
        "gating_entropy": policy.gating_entropy(contexts),
    }


def step(state: TrialState, task: Task, timing: dict[str, float] | None = None) -> dict[str, Any]:
    """Run one iteration (learning rollouts, update and, every ``eval_every`` iterations and after
    the last, evaluation) and record its metrics.

    ``n_updated``, ``n_starved`` and ``n_failed`` count the components the update changed, left
    alone for lack of weight, and failed on (from the core metrics ``updated``, ``starved``,
    ``failed``; ``n_failed`` also counts a failed gating update).

    ``timing``, if given, receives the seconds of each phase (:data:`PHASES`: ``sampling`` —
    contexts and the policy's samples —, ``evaluate`` — the learning rollouts —, ``update`` and
    ``evaluation``); they enter no result.
    """
    start = time.perf_counter()
    clock = _Phases(start, timing)
    config, rngs = state.config, state.rngs
    samples = config.budget.samples
    learned = learn_once(
        state.learner, task, samples, (rngs["contexts"], rngs["sampling"]), clock.mark
    )
    contexts, rewards, metrics, K = learned
    check_core_metrics(metrics, K)
    policy = state.learner.policy
    curriculum = chooses_contexts(state.learner)
    evaluated = config.is_evaluated(state.iteration + 1)
    # NaN rewards: only with nonfinite="drop"; no rollouts: a curriculum learner's step without any
    record: dict[str, Any] = {
        "mean_reward": float(np.nanmean(rewards)) if rewards.size else float("nan")
    }
    if evaluated:
        record.update(evaluate_policy(task, policy, rngs["evaluation"], config.eval_samples))
        if isinstance(task, MeasuresTestPerformance):
            performance = task.test_performance(policy, rngs["evaluation"])
            record.update({f"test_{key}": float(v) for key, v in performance.items()})
        if curriculum:
            record.update(
                _gating(policy, task.sample_contexts(GATING_CONTEXTS, rngs["evaluation"]))
            )
    if not curriculum:
        record.update(_gating(policy, contexts))
    record.update(
        n_failed=int(np.sum(metrics["failed"])) + int(bool(metrics["gating_failed"])),
        n_starved=int(np.sum(metrics["starved"])),
        n_updated=int(np.sum(metrics["updated"])),
    )
    record.update({f"tell_{key}": value for key, value in metrics.items()})
    if curriculum:
        previous = state.log.records[-1]["rollouts"] if state.log.records else 0
        record["rollouts"] = int(previous) + int(rewards.shape[0])
    clock.mark("evaluation")
    state.log.append(record)
    state.iteration += 1
    state.wall_time.append(time.perf_counter() - start)
    return record


def presentation(task: Task) -> dict[str, Any]:
    """How a task's results are shown (:attr:`TrialResult.presentation`), from its protocols."""
    axis = task.reward_axis if isinstance(task, DeclaresRewardAxis) else "linear"
    if axis not in REWARD_AXES:
        raise ValueError(
            f"reward_axis: {type(task).__qualname__}.reward_axis must be one of "
            f"{', '.join(REWARD_AXES)}, got {axis!r}"
        )
    return {"reward_axis": axis}


def finish(state: TrialState, task: Task) -> TrialResult:
    """The results of a state whose iterations are all done: metrics, best-sub-policy curve, final
    policy and, for tasks with the protocols, the scene and the summary metrics."""
    if not state.done:
        raise ValueError(
            f"state: trial {state.index} has done {state.iteration} of "
            f"{state.config.iterations} iterations"
        )
    arrays = state.log.arrays()
    sub_reward = arrays["sub_reward"]
    best = int(np.argmax(np.where(np.isnan(sub_reward[-1]), -np.inf, sub_reward[-1])))
    policy = state.learner.policy
    arrays.update(
        best_component=np.array(best),
        best_reward=sub_reward[:, best].copy(),
        final_active=arrays["gating_mean"][-1][: policy.n_components] >= ACTIVE_THRESHOLD,
        **policy.to_arrays("policy_"),
    )
    shown = presentation(task)
    if isinstance(task, DrawsScene):
        scene = task.scene(
            policy, state.rngs["evaluation"], n_per_component=state.config.eval_samples
        )
        arrays["trajectories"] = scene.paths
        if scene.outline is not None:
            arrays["scene_outline"] = scene.outline
        if scene.poses is not None:
            arrays["scene_poses"] = scene.poses
        if scene.targets is not None:
            arrays["scene_targets"] = scene.targets
        arrays["scene_target_radius"] = np.array(float(scene.target_radius))
        shown["scene_unit"] = scene.unit
        shown["scene_key"] = dict(scene.key)
    if isinstance(task, ReportsSummary):
        summary = task.summary_metrics(dict(arrays))
        shown["summary"] = []  # a list: the task's order survives the JSON file's sorted keys
        for name, metric in summary.items():
            if not isinstance(metric, SummaryMetric):
                raise ValueError(
                    f"summary_metrics: {type(task).__qualname__} must return SummaryMetric "
                    f"values, got {type(metric).__name__} for {name!r}"
                )
            arrays[f"summary_{name}"] = np.array(float(metric.value))
            shown["summary"].append({"name": name, "label": metric.label, "format": metric.format})
    return TrialResult(
        state.config, state.index, arrays, np.asarray(state.wall_time), presentation=shown
    )


def run_trial(config: ExperimentConfig, index: int) -> TrialResult:
    """Run trial ``index`` of ``config`` from start to end in memory (no files).

    Single-threaded like the runner's trials (:func:`~ladips.experiments.executor.single_threaded`):
    multi-threaded BLAS sums in another order, and a trial's numbers would depend on the cores of
    the machine (they did: 0.854 vs 0.838 landed after 100 table tennis iterations).
    """
    with single_threaded():
        task = build_task(config)
        state = start_trial(config, index, task)
        while not state.done:
            step(state, task)
        return finish(state, task)
