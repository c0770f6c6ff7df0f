"""What a task is: the :class:`Task` protocol and the optional protocols the experiment runner uses.

A task is any object with batched ``sample_contexts`` / ``evaluate`` and an ``initial_policy`` (the
start of every trial), plus ``dim_context`` and ``dim_theta`` — no base class to inherit. The runner
(:mod:`ladips.experiments`) checks the optional capabilities below with ``isinstance`` against these
runtime-checkable protocols, never by probing attribute names:

* :class:`EvaluatesSubpolicies` — the task evaluates every sub-policy on its own (per-iteration
  evaluation metrics); without it the runner draws ``n_per_component`` rollouts per sub-policy through
  :meth:`Task.evaluate` and averages their rewards;
* :class:`DrawsScene` — the task returns a :class:`Scene` (sub-policy paths and what surrounds them)
  for the trajectory figure;
* :class:`ReportsSummary` — the task computes its own final metrics (:class:`SummaryMetric`) for the
  results table (reaching: the diversity distance and the reaching points covered);
* :class:`DeclaresRewardAxis` — the task says how its reward axis is drawn (:data:`REWARD_AXES`);
  without it the axis is linear;
* :class:`Renders` — the task writes pictures and a video of a policy's sub-policies
  (``ladips render``; reaching: with MuJoCo, :mod:`ladips.tasks.render`);
* :class:`DrawsFigures` — the task draws its own figures of a final policy for ``ladips reproduce``
  (table tennis: the paper's Fig. 3 and an animation of learned strokes);
* :class:`DeclaresContextBounds` — the task says which contexts it accepts (a box): a learner that
  chooses its own training contexts (a curriculum learner, ``chooses_contexts = True``: SVSL) runs
  only on such a task (:func:`ladips.learners.curriculum.check_curriculum_task`); ``sample_contexts``
  stays the test distribution;
* :class:`MeasuresTestPerformance` — the task measures a policy as it plays on its test
  distribution (obstacle reacher: mean reward and success rate on 1,000 targets); the runner
  records the result at every evaluated iteration as ``test_<name>``;
* :class:`ProvidesLocalExperts` — the task has a start for a local mixture of experts
  (:class:`~ladips.policy.local_experts.LocalExpertsPolicy`), the policy SVSL learns.

A minimal task (the README's "Bring your own task" has a runnable one):

>>> import numpy as np, ladips
>>> class Parabola:
...     dim_context, dim_theta = 1, 2
...     def sample_contexts(self, n, rng):
...         return rng.uniform(-1, 1, size=(n, 1))
...     def evaluate(self, contexts, thetas, components=None):
...         return -np.sum((thetas - contexts) ** 2, axis=1)
...     def initial_policy(self, K, rng):
...         return ladips.GaussianMixturePolicy.from_means(
...             rng.standard_normal((K, 2)), np.eye(2), dim_context=1)
>>> isinstance(Parabola(), Task), isinstance(Parabola(), DrawsScene)
(True, False)
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from ..policy import GaussianMixturePolicy
    from ..policy.local_experts import ComponentStart, LocalExpertsPolicy

__all__ = [
    "REWARD_AXES",
    "SCENE_KEY",
    "DeclaresContextBounds",
    "DeclaresRewardAxis",
    "DrawsFigures",
    "DrawsScene",
    "EvaluatesSubpolicies",
    "MeasuresTestPerformance",
    "ProvidesLocalExperts",
    "Renders",
    "ReportsSummary",
    "Scene",
    "SummaryMetric",
    "Task",
    "outside_bounds",
]

REWARD_AXES = ("linear", "log-negative", "symlog")
"""How a reward axis may be drawn: ``linear``; ``log-negative`` — −reward on a log axis when every
value is negative (rewards whose optimum is 0 and that span orders of magnitude), else symlog;
``symlog``."""


@runtime_checkable
class Task(Protocol):
    """A contextual episodic task, evaluated over whole batches.

    Attributes
    ----------
    dim_context : int
        dx, the context dimension (0 for a task without context).
    dim_theta : int
        dθ, the dimension of the parameters a rollout is run with.
    """

    dim_context: int
    dim_theta: int

    def sample_contexts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` contexts from the task's context distribution, shape (n, dx); all randomness from
        ``rng``."""
        ...

    def evaluate(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray | None = None
    ) -> np.ndarray:
        """The return of one rollout per row, shape (n,), for contexts (n, dx) and parameters
        (n, dθ). ``components`` (n,) int — the sub-policy that drew each row — is given by the
        runner; a task whose rollouts depend on it (e.g. a stroke per group) reads it, others ignore
        it. NaN or inf rewards are refused by the learners (or dropped with ``nonfinite="drop"``)."""
        ...

    def initial_policy(self, K: int, rng: np.random.Generator) -> GaussianMixturePolicy:
        """The policy every trial starts from: K sub-policies over (dx, dθ), drawn with ``rng``."""
        ...


@runtime_checkable
class EvaluatesSubpolicies(Protocol):
    """A task that evaluates every sub-policy of a policy on its own.

    The returned mapping holds ``reward`` (K,), the average reward of each sub-policy (required),
    and any further metrics: the runner records every numeric entry that is a scalar or an array of
    shape (K,) or (K, m) under its own name, once per iteration (e.g. reaching's ``diversity``,
    ``point_distance`` (K, 6) and ``diverged`` (K,)); larger entries (paths) are not recorded — draw
    them with :class:`DrawsScene`.
    """

    def evaluate_subpolicies(
        self, policy: GaussianMixturePolicy, rng: np.random.Generator, n_per_component: int = 10
    ) -> Mapping[str, Any]:
        """Fresh-context rollouts of every sub-policy (``n_per_component`` each)."""
        ...


SCENE_KEY = ("outline", "paths", "targets", "last_target", "circles")
"""What a :class:`Scene`'s key can name."""


@dataclass(frozen=True)
class Scene:
    """What the trajectory figure draws of one policy, in the task's 2-D workspace.

    Attributes
    ----------
    paths : array, shape (K, T, 2)
        A path per sub-policy (reaching: its mean end-effector path); the figure draws the active
        sub-policies' paths.
    outline : array, shape (M, 2), optional
        A polyline drawn in grey under the paths (reaching: the arm at its start pose).
    targets : array, shape (P, 2), optional
        Points drawn over the paths, the last one in red (reaching: via points, then the final point).
    target_radius : float
        Radius of the dashed circle drawn around each target (0: none).
    unit : str
        Unit of the axes (``"m"`` gives the labels "x [m]", "y [m]").
    poses : array, shape (K, F, M, 2), optional
        Polylines of the robot at F instants of each sub-policy's path, drawn in shades of grey
        (light early, dark late) under the path (reaching: the arm, paper Fig. 2 left).
    key : mapping of str to str
        The figure's key: what the ``"outline"``, the ``"paths"``, the ``"targets"``, the last
        target (``"last_target"``, red) and the ``"circles"`` show (entries left out get none).
    """

    paths: np.ndarray
    outline: np.ndarray | None = None
    targets: np.ndarray | None = None
    target_radius: float = 0.0
    unit: str = ""
    poses: np.ndarray | None = None
    key: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        paths = np.asarray(self.paths, dtype=float)
        if paths.ndim != 3 or paths.shape[2] != 2:
            raise ValueError(f"paths must have shape (K, T, 2), got {paths.shape}")
        object.__setattr__(self, "paths", paths)
        for name in ("outline", "targets"):
            value = getattr(self, name)
            if value is not None:
                value = np.asarray(value, dtype=float)
                if value.ndim != 2 or value.shape[1] != 2:
                    raise ValueError(f"{name} must have shape (M, 2), got {value.shape}")
                object.__setattr__(self, name, value)
        if self.poses is not None:
            poses = np.asarray(self.poses, dtype=float)
            if poses.ndim != 4 or poses.shape[0] != paths.shape[0] or poses.shape[3] != 2:
                raise ValueError(f"poses must have shape (K, F, M, 2), got {poses.shape}")
            object.__setattr__(self, "poses", poses)
        if not float(self.target_radius) >= 0:
            raise ValueError(f"target_radius must be ≥ 0, got {self.target_radius!r}")
        unknown = set(self.key) - set(SCENE_KEY)
        if unknown:
            raise ValueError(
                f"key: unknown entries {sorted(unknown)}, expected some of {SCENE_KEY}"
            )
        object.__setattr__(self, "key", {k: str(v) for k, v in self.key.items()})


@runtime_checkable
class DrawsScene(Protocol):
    """A task that can show a policy's sub-policies in a 2-D picture (:class:`Scene`)."""

    def scene(
        self, policy: GaussianMixturePolicy, rng: np.random.Generator, n_per_component: int = 10
    ) -> Scene:
        """The scene of ``policy`` (rollouts, if any, drawn with ``rng``)."""
        ...


@dataclass(frozen=True)
class SummaryMetric:
    """One task-specific final metric of a trial, a column of the results table.

    Attributes
    ----------
    label : str
        Column header (e.g. "points covered ≤ 0.1 m (of 6)").
    value : float
        The trial's value (NaN: not available).
    format : str
        Format spec of the value in the table (e.g. ".2f").
    """

    label: str
    value: float
    format: str = ".3g"


@runtime_checkable
class ReportsSummary(Protocol):
    """A task that computes its own final metrics from a finished trial's arrays."""

    def summary_metrics(self, arrays: Mapping[str, np.ndarray]) -> dict[str, SummaryMetric]:
        """name -> metric, from the trial's arrays (per-iteration metrics, first axis iteration,
        and ``final_active`` (K,) bool: the sub-policies active at the end)."""
        ...


@runtime_checkable
class DeclaresRewardAxis(Protocol):
    """A task that says how its reward curves are drawn: ``reward_axis`` ∈ :data:`REWARD_AXES`."""

    reward_axis: str


@runtime_checkable
class Renders(Protocol):
    """A task that renders a policy's learned sub-policies to files (``ladips render RUN_DIR``).

    :func:`ladips.experiments.render.render_run` rebuilds the task and the final policy of a finished
    trial and calls :meth:`render_subpolicies`; the task picks what to show (reaching: each active
    sub-policy's mean rollout; table tennis: strokes returning balls) and writes the files with the
    helpers of :mod:`ladips.tasks.render` (``write_png``, ``write_gif``, ``OffscreenRenderer``).
    """

    def render_subpolicies(
        self,
        policy: GaussianMixturePolicy,
        rng: np.random.Generator,
        out_dir: str | os.PathLike,
        *,
        width: int = 640,
        height: int = 480,
    ) -> Sequence[Path]:
        """Write a picture per learned sub-policy and a video of them into ``out_dir`` (which
        exists); return the written paths. Randomness (contexts, balls) only from ``rng``."""
        ...


@runtime_checkable
class DrawsFigures(Protocol):
    """A task that draws its own pictures of a policy (``ladips reproduce``; table tennis: paper
    Fig. 3 and a GIF of learned strokes; the obstacle reacher: each component's context region and
    postures).

    ``policy`` is the learner's own model: a softmax-gated mixture, or SVSL's local mixture of
    experts (a task that draws only mixtures takes its
    :meth:`~ladips.policy.local_experts.LocalExpertsPolicy.as_mixture`)."""

    def draw_figures(
        self,
        policy: GaussianMixturePolicy | LocalExpertsPolicy,
        out: str | os.PathLike,
        rng: np.random.Generator,
        *,
        prefix: str = "",
        animate: bool = True,
        title: str = "",
    ) -> list[Path]:
        """Write pictures of ``policy`` into folder ``out``, file names starting with ``prefix``
        (animations only with ``animate``), ``title`` naming the policy (its learner and trial);
        return the paths."""
        ...


@runtime_checkable
class DeclaresContextBounds(Protocol):
    """A task that accepts the contexts of a box, so that a learner may choose its own.

    Attributes
    ----------
    context_bounds : array, shape (2, dx)
        (low, high) of the accepted contexts; what a context outside costs is the task's to say
        (the obstacle reacher penalises it, a task may refuse it with a ``ValueError``).
    """

    context_bounds: np.ndarray


def outside_bounds(contexts: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """bool (n,): a coordinate of the context (row of ``contexts`` (n, dx)) lies outside the box
    ``bounds`` (2, dx) of a :class:`DeclaresContextBounds` task (the bounds are inside)."""
    low, high = bounds
    return np.any((contexts < low) | (contexts > high), axis=1)


@runtime_checkable
class MeasuresTestPerformance(Protocol):
    """A task that measures a whole policy as it plays on the task's test distribution."""

    def test_performance(
        self,
        policy: GaussianMixturePolicy | LocalExpertsPolicy,
        rng: np.random.Generator,
        n: int = 1000,
    ) -> Mapping[str, float]:
        """name -> value (e.g. ``reward``, ``success``) of ``n`` rollouts: contexts from
        ``sample_contexts``, the sub-policy from the policy's gating, θ from that sub-policy; all
        randomness from ``rng``."""
        ...


@runtime_checkable
class ProvidesLocalExperts(Protocol):
    """A task with a start for a local mixture of experts (SVSL's model).

    Attributes
    ----------
    component_start : ComponentStart
        Where a component added during learning starts.
    """

    component_start: ComponentStart

    def initial_local_experts(self, K: int, rng: np.random.Generator) -> LocalExpertsPolicy:
        """K components drawn from ``component_start`` with ``rng``."""
        ...
