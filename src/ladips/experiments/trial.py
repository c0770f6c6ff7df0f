"""One trial: a pure function of (configuration, trial index) → results, as a restorable state machine.

Seeds (SPEC §5): the experiment's ``numpy.random.SeedSequence(config.seed)`` is spawned per trial —
trial i gets ``SeedSequence(seed, spawn_key=(i,))``, the i-th child, whatever the order or the process
it runs in — and each trial's sequence is spawned per purpose into four independent generators:

* ``contexts``   — the contexts of the learning rollouts,
* ``sampling``   — the policy's samples of the learning rollouts,
* ``init``       — the initial policy,
* ``evaluation`` — the evaluation rollouts (curves and metrics), separate from the learning samples
  and not counted in the learning budget.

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

from .config import ExperimentConfig
from .factory import build_learner, build_task

__all__ = [
    "ACTIVE_THRESHOLD",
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

ACTIVE_THRESHOLD = 0.01
"""A sub-policy is active if its mean gating probability is at least this."""


def trial_seeds(seed: int, index: int) -> dict[str, np.random.SeedSequence]:
    """The per-purpose seed sequences of trial ``index`` of an experiment seeded with ``seed``.

    ``SeedSequence(seed, spawn_key=(index,))`` equals ``SeedSequence(seed).spawn(n)[index]``, so a
    trial's numbers do not depend on how many trials there are or in which order they run.
    """
    trial = np.random.SeedSequence(seed, spawn_key=(int(index),))
    return dict(zip(PURPOSES, trial.spawn(len(PURPOSES)), strict=True))


class MetricsLog:
    """Per-iteration records (dicts of scalars and arrays) stacked into arrays on demand.

    A key missing in some iterations is filled with NaN there; values that are not numeric, or whose
    shape changes between iterations, are left out of :meth:`arrays`.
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
                continue
            if len(present) == len(values):
                out[key] = np.stack(values)
            else:
                filler = np.full(shape, np.nan)
                out[key] = np.stack([filler if v is None else v.astype(float) for v in values])
        return out


@dataclass
class TrialState:
    """Everything a trial needs to continue: restore it and :func:`step` gives the same numbers.

    Attributes
    ----------
    config : ExperimentConfig
    index : int
        Trial index.
    learner : Learner
        Holds the current policy and any reuse buffer.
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
    learner: Any
    rngs: dict[str, np.random.Generator]
    log: MetricsLog = field(default_factory=MetricsLog)
    wall_time: list[float] = field(default_factory=list)
    iteration: int = 0

    @property
    def done(self) -> bool:
        """Whether all iterations of the configuration are done."""
        return self.iteration >= self.config.iterations


@dataclass
class TrialResult:
    """The reproducible arrays of a finished trial and its wall times.

    Attributes
    ----------
    config : ExperimentConfig
    index : int
    arrays : dict of str -> array
        Per-iteration metrics (first axis: iteration), ``tell_*`` the learner's own metrics, and the
        final policy (``policy_A``, ``policy_cov``, ``policy_rho``), ``best_reward`` (the
        best-sub-policy curve), ``best_component``, ``final_active`` and, for tasks that offer them,
        ``trajectories`` (K, steps, 2) — the mean end-effector path of every sub-policy — with
        ``scene_arm`` and ``scene_points`` for the picture.
    wall_time : array, shape (iterations,)
    """

    config: ExperimentConfig
    index: int
    arrays: dict[str, np.ndarray]
    wall_time: np.ndarray


def start_trial(config: ExperimentConfig, index: int, task: Any | None = None) -> TrialState:
    """The state before the first iteration of trial ``index``."""
    if not int(index) >= 0:
        raise ValueError(f"index must be ≥ 0, got {index}")
    task = build_task(config) if task is None else task
    rngs = {
        name: np.random.default_rng(seq) for name, seq in trial_seeds(config.seed, index).items()
    }
    policy = task.initial_policy(config.components, rngs["init"])
    return TrialState(
        config=config, index=int(index), learner=build_learner(config, policy), rngs=rngs
    )


def evaluate_policy(
    task: Any, policy: Any, rng: np.random.Generator, n_per_component: int
) -> dict[str, Any]:
    """Evaluation rollouts of every sub-policy: ``sub_reward`` (K,), ``diversity`` and, if the task
    offers them, ``point_distance`` (K, points) and ``diverged`` (K,) (fraction of diverged rollouts).

    Uses ``task.evaluate_subpolicies`` when the task has it; otherwise draws ``n_per_component``
    contexts per sub-policy, samples from that sub-policy and averages the rewards (diversity NaN).
    """
    if hasattr(task, "evaluate_subpolicies"):
        out = task.evaluate_subpolicies(policy, rng, n_per_component=n_per_component)
        result = {"sub_reward": out["reward"], "diversity": out.get("diversity", np.nan)}
        for key in ("point_distance", "diverged"):
            if key in out:
                result[key] = out[key]
        return result
    K = policy.n_components
    components = np.repeat(np.arange(K), n_per_component)
    contexts = task.sample_contexts(components.shape[0], rng)
    thetas, _ = policy.sample(contexts, rng, components=components)
    rewards = task.evaluate(contexts, thetas, components=components)
    return {"sub_reward": rewards.reshape(K, n_per_component).mean(axis=1), "diversity": np.nan}


def _counts(metrics: dict[str, Any]) -> tuple[int, int]:
    """Failed duals and starved components of one update, whatever the learner calls them."""
    if "failures" in metrics:
        failed = int(metrics["failures"])
    else:
        failed = int(np.sum(metrics.get("sub_failed", 0)) + np.sum(metrics.get("gating_failed", 0)))
        failed += int(np.sum(metrics.get("failed", 0)))
    starved = int(np.sum(metrics.get("sub_starved", metrics.get("starved", 0))))
    return failed, starved


def _updated(metrics: dict[str, Any], K: int) -> int:
    """Sub-policies one update changed: neither starved nor failed (LaDiPS, C-MORE: per component;
    HiREPS, C-REPS: a failed update keeps every option)."""
    if "sub_starved" in metrics:
        kept = np.asarray(metrics["sub_starved"], bool) | np.asarray(
            metrics.get("sub_failed", False), bool
        )
        return int(K - np.sum(np.broadcast_to(kept, (K,))))
    if bool(np.any(metrics.get("failed", False))):
        return 0
    return int(K - np.sum(np.broadcast_to(np.asarray(metrics.get("starved", False), bool), (K,))))


def step(state: TrialState, task: Any) -> dict[str, Any]:
    """Run one iteration (learning rollouts, update, evaluation) and record its metrics."""
    start = time.perf_counter()
    config, learner, rngs = state.config, state.learner, state.rngs
    contexts = task.sample_contexts(config.samples, rngs["contexts"])
    thetas, components = learner.ask(contexts, rngs["sampling"], return_components=True)
    rewards = task.evaluate(contexts, thetas, components=components)
    metrics = learner.tell(contexts, thetas, rewards)
    policy = learner.policy
    evaluation = evaluate_policy(task, policy, rngs["evaluation"], config.eval_samples)
    gating = policy.gating_probs(contexts)
    failed, starved = _counts(metrics)
    record = {
        "mean_reward": float(np.nanmean(rewards)),  # NaN rewards: only with nonfinite="drop"
        **evaluation,
        "gating_mean": gating.mean(axis=0),
        "active": int(np.sum(gating.mean(axis=0) >= ACTIVE_THRESHOLD)),
        "gating_entropy": policy.gating_entropy(contexts),
        "n_failed": failed,
        "n_starved": starved,
        "n_updated": _updated(metrics, policy.n_components),
    }
    record.update({f"tell_{key}": value for key, value in metrics.items()})
    state.log.append(record)
    state.iteration += 1
    state.wall_time.append(time.perf_counter() - start)
    return record


def finish(state: TrialState, task: Any) -> TrialResult:
    """The results of a state whose iterations are all done: metrics, best-sub-policy curve, final
    policy and (if the task offers them) the sub-policies' mean trajectories."""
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
        final_active=arrays["gating_mean"][-1] >= ACTIVE_THRESHOLD,
        policy_A=np.array(policy.A),
        policy_cov=np.array(policy.cov),
        policy_rho=np.array(policy.rho),
    )
    if hasattr(task, "mean_trajectories"):
        arrays["trajectories"] = np.asarray(
            task.mean_trajectories(
                policy, state.rngs["evaluation"], n_per_component=state.config.eval_samples
            )
        )
    arrays.update(_scene(task))
    return TrialResult(state.config, state.index, arrays, np.asarray(state.wall_time))


def _scene(task: Any) -> dict[str, np.ndarray]:
    """What the trajectory figure draws besides the paths: ``scene_arm`` (joints, 2), the arm at the
    start pose of context 0, and ``scene_points`` (points, 2), the reaching points (last = final)."""
    scene = {}
    if hasattr(task, "reaching_points"):
        scene["scene_points"] = np.asarray(task.reaching_points, dtype=float)
    arm = getattr(task, "arm", None)
    if arm is not None and hasattr(task, "start_angles"):
        start = task.start_angles(np.zeros((1, task.dim_context)))
        scene["scene_arm"] = np.asarray(arm.joint_positions(start)[0], dtype=float)
    return scene


def run_trial(config: ExperimentConfig, index: int) -> TrialResult:
    """Run trial ``index`` of ``config`` from start to end in memory (no files)."""
    task = build_task(config)
    state = start_trial(config, index, task)
    while not state.done:
        step(state, task)
    return finish(state, task)
