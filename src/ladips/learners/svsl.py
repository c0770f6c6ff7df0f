r"""SVSL: a local mixture of experts that chooses its training contexts (docs/algorithms.md §11).

Celik, Zhou, Li, Becker, Neumann, *Specializing Versatile Skill Libraries using Local Mixture of
Experts* (CoRL 2021). The model π(θ, c) = Σ_o π(o) π(c|o) π(θ|c, o) is a
:class:`~ladips.policy.local_experts.LocalExpertsPolicy`. Each component o maximises its own term of
the lower bound (§11.2), with the auxiliaries π̃(o|c, θ) and π̃(o|c) the current model's
posteriors, recomputed from the buffered samples before every step:

* **context step** (§11.4): MORE on c, the sub-policy step of :mod:`ladips.learners.subpolicy`
  with no context (ψ = (1)), on the targets
  r̃_i = R_i + α log π̃(o|c_i, θ_i) + α H(π(θ|c, o)) + (β − α) log π̃(o|c_i), with the fixed entropy
  bonus β: KL(π(c|o) ‖ q(c|o)) ≤ ε_c, H(π(c|o)) ≥ H₀ + γ (H(q(c|o)) − H₀); the new covariance's
  eigenvalues clipped to [σ_min², σ_max²] when the clipped distribution still meets both bounds;
* **expert step** (§11.3): contextual MORE, the same step on z = (θ, c) with the targets
  R_i + α log π̃(o|c_i, θ_i), the buffer's sample weights and the entropy bonus α:
  E_c KL(π(θ|c, o) ‖ q) ≤ ε_θ, H ≥ H₀ + γ (H(q) − H₀);
* **weight step** (§11.5): π(o) ∝ q(o)^{η/(η+ω+β)} exp(r_o/(η+ω+β)), KL(π(o) ‖ q(o)) ≤ ε_o and
  H(π(o)) ≥ γ_o H(q(o)), r_o the mean over o's buffer of r̃_i − V(c_i) plus β H(π(c|o)), with V
  a Nadaraya–Watson baseline of the task rewards (:func:`~ladips.learners.categorical.categorical_step`
  on the targets of :mod:`ladips.learners.svsl_weights`).

A fixed entropy bonus b (α or β, divided by the standard deviation of the step's targets, since the
reward models are standardised) enters the sub-policy dual as a floor on its entropy multiplier:
max E[r] + b H s.t. KL ≤ ε, H ≥ β′ has the dual of the step without bonus with ω + b in place of ω
and ω ≥ 0, so the closed form is τ = η + ω + b (:class:`~ladips.learners.bonus.BonusProblem`;
both MORE steps are :func:`~ladips.learners.bonus.more_step`, the clipping
:func:`~ladips.learners.bonus.clip_covariance`).

**The schedule** (§11.6, :class:`SVSLParams`): phase 0 trains the initial components, then each
of ``n_additions`` phases first deletes the newest component if the mean reward of its buffer is
below ``delete_factor`` times the mean of the others' (rewards are negative), then adds a component
from ``start`` (:class:`~ladips.policy.local_experts.ComponentStart`) and makes π(o) uniform: with
``start_candidates`` = 0 its context mean is drawn at random (the authors'), with M ≥ 1 it is the
one of least model context density π(c) among M targets uniform in the task's box, where the model
covers the box worst (§11.6.1). A phase has ``iterations_per_component`` iterations; each updates the contexts
and then the expert of the newest component, and of every component on the iterations that are
multiples of ``fine_tune_every`` (fine-tuning). Then ``weight_iterations`` weight steps, with
experts and contexts frozen, on one fresh buffer per component; at the end every component with
π(o) ≤ ``remove_threshold`` is removed. A start with one expert per group gives component j the
expert and group j mod G (a task such as table tennis reads a sample's stroke from its component's
index); removal would renumber components, so such a start needs ``remove_threshold = 0``
(docs/algorithms.md §11.10).

**Samples** (§11.7): each component keeps a buffer of its newest N_buf = ⌊f (1 + d + d(d+1)/2)⌋
samples (d = dc + dθ, f = ``buffer_factor``); a component's first iteration draws N_buf rollouts,
later ones ⌊g N_c⌋ + ⌊g N_buf⌋ (g = ``new_fraction``, N_c = ⌊f (1 + dc + dc(dc+1)/2)⌋), each
c ~ π(c|o), θ ~ π(θ|c, o). With ``balance_reuse`` = 1 (the default) both steps weigh the buffer
by the balance heuristic of the other learners' reuse (docs/algorithms.md §6, §11.7),
c_i = π_now(c_i, θ_i|o) / Σ_t (n_t/n) π_t(c_i, θ_i|o) over the versions t of the component that
drew its samples (:class:`~ladips.learners.curriculum.SampleBuffer`); 0 gives the authors' uniform
weights. A component whose weights' ESS is below ``min_ess`` is starved. A component is updated as
a whole: if its context step or its expert step fails it keeps both its old context distribution
and its old expert (``failed``; docs/algorithms.md §8.3).

**Departures from the authors' code**, all stated in docs/algorithms.md §11.9: one batch of rollouts
per iteration, drawn before both steps (the authors draw the expert step's after the context step,
from π(c|o) moved by a KL of at most 0.001); the reward models are ladips's
(:func:`~ladips.learners.subpolicy.fit_quadratic_model`: per-column standardisation, the quadratic
part projected to be negative semi-definite) and the duals its solvers; the bounds are checked on
every returned distribution; probabilities are kept in log space (no floor at 1e-20); the weight
step's dual is solved on standardised targets; the buffers carry balance-heuristic weights
(``balance_reuse``); by default a new component starts where the model covers the box worst
(``start_candidates``, §11.6.1).

**Curriculum interface.** The learner chooses its training contexts: :meth:`SVSL.ask` returns
(contexts, thetas) of the size its schedule needs, :meth:`SVSL.tell` takes their rewards. A task's
``sample_contexts`` stays the test distribution; a task must declare the contexts it accepts
(``context_bounds``), checked by :func:`check_curriculum_task`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .._math import log_softmax, logsumexp
from .._validation import check_array, check_rng
from ..policy import linear_features
from ..policy.features import n_quadratic_features
from ..policy.local_experts import ComponentStart, LocalExpertsPolicy
from ..policy.mixture import gating_kl_and_entropy, gaussian_log_density
from .base import _BLAS, NONFINITE_CHOICES, check_reward_scale, watch_starvation
from .bonus import BonusProblem, clip_covariance, more_step
from .categorical import categorical_step
from .curriculum import ComponentVersion, SampleBuffer, check_curriculum_task
from .params import POSITIVE, HyperParameters, Range, param
from .subpolicy import MIN_ESS
from .svsl_weights import weight_phase_data, weight_rewards

__all__ = [
    "SVSL",
    "BonusProblem",
    "SVSLParams",
    "categorical_step",
    "check_curriculum_task",
    "sample_sizes",
]

_UNIT = Range(0.0, 1.0)
_COUNT = Range(0.0)


@dataclass(frozen=True)
class SVSLParams(HyperParameters):
    """Hyper-parameters of :class:`SVSL`; defaults are the authors' settings of the obstacle
    reacher (docs/algorithms.md §11.9) but for ``start_candidates`` (1000: a new component starts
    where the model covers the box worst, §11.6.1; 0 is the authors' random start)."""

    alpha: float = param(1e-4, "α, weight of the experts' entropy and of log π̃(o|c,θ)", Range(0.0))
    beta: float = param(
        1.0, "β ≥ α, weight of the context entropies, of log π̃(o|c) and of H(π(o))", Range(0.0)
    )
    expert_kl: float = param(0.01, "ε_θ, bound on the expected KL of an expert step", POSITIVE)
    context_kl: float = param(0.001, "ε_c, bound on the KL of a context step", POSITIVE)
    weight_kl: float = param(0.01, "ε_o, bound on the KL of a weight step", POSITIVE)
    entropy_floor: float = param(
        -75.0, "H₀: expert and context entropies may fall to H₀ + γ (H − H₀) per step", Range()
    )
    entropy_keep: float = param(0.99, "γ of the expert and context entropy bounds", _UNIT)
    weight_entropy_keep: float = param(0.99, "γ_o: H(π(o)) ≥ γ_o H(q(o)) per step", _UNIT)
    n_additions: float = param(60, "components added one after another", _COUNT)
    iterations_per_component: float = param(
        350, "T_c, iterations of each phase (the initial one and after each addition)", Range(1.0)
    )
    fine_tune_every: float = param(
        50, "every component is updated on the iterations that are multiples of this", Range(1.0)
    )
    weight_iterations: float = param(100, "T_w, weight steps at the end", _COUNT)
    start_candidates: float = param(
        1000,
        "0: an added component's context mean drawn by start.draw (the authors'); M ≥ 1: the "
        "least covered of M candidates uniform in start.context_bounds (§11.6.1)",
        _COUNT,
    )
    delete_factor: float = param(
        5.0,
        "delete the newest component if its mean reward < this × the others' (0: never)",
        Range(0.0),
    )
    remove_threshold: float = param(
        1e-6, "components with π(o) ≤ this are removed at the end", _UNIT
    )
    buffer_factor: float = param(
        1.5, "N_buf = ⌊f (1 + d + d(d+1)/2)⌋ samples per component, d = dc + dθ", POSITIVE
    )
    new_fraction: float = param(
        0.6, "g: new rollouts per iteration, ⌊g N_c⌋ + ⌊g N_buf⌋ per updated component", _UNIT
    )
    context_std_min: float = param(5e-5, "σ_min of the context covariance clipping", POSITIVE)
    context_std_max: float = param(3.0, "σ_max of the context covariance clipping", POSITIVE)
    ridge: float = param(1e-10, "ridge of the reward models, on standardised features", POSITIVE)
    tol: float = param(
        1e-3, "tolerance of the bound checks (relative KL, absolute entropy)", POSITIVE
    )
    min_ess: float | None = param(
        None,
        f"a component whose buffer's weights have a lower ESS is starved (default {MIN_ESS:g})",
        _COUNT,
    )
    balance_reuse: float = param(
        1,
        "1: the buffered samples of older versions get the balance-heuristic weights (§11.7); "
        "0: uniform weights (the authors')",
        Range(0.0, 1.0),
    )


_INTEGER_PARAMS = (
    "balance_reuse",
    "n_additions",
    "start_candidates",
    "iterations_per_component",
    "fine_tune_every",
    "weight_iterations",
)


def sample_sizes(dim_context: int, dim_theta: int, params: SVSLParams) -> tuple[int, int]:
    """(N_buf, rollouts of a later iteration) per component (docs/algorithms.md §11.7)."""
    f, g = params.buffer_factor, params.new_fraction
    n_buffer = int(f * n_quadratic_features(dim_context + dim_theta))
    n_context = int(f * n_quadratic_features(dim_context))
    return n_buffer, int(g * n_context) + int(g * n_buffer)


# ============================================================================ the learner


class SVSL:
    """SVSL on a :class:`~ladips.policy.local_experts.LocalExpertsPolicy` (docs/algorithms.md §11).

    Parameters
    ----------
    policy : LocalExpertsPolicy
        The initial components (the authors start with one).
    params : SVSLParams, optional
        The hyper-parameters (default ``SVSLParams()``, the authors' settings); keyword arguments
        named like its fields override single values.
    start : ComponentStart, optional
        Where added components start (e.g. ``PlanarObstacle().component_start``); required when
        ``n_additions > 0``.
    nonfinite : {"raise", "drop"}
        What ``tell`` does with NaN or infinite rewards.

    Notes
    -----
    ``ask(rng)`` takes no batch size: the schedule fixes how many rollouts each iteration needs
    (N_buf for a new component, ⌊g N_c⌋ + ⌊g N_buf⌋ for each later update, N_buf per component at
    the start of the weight phase and none after), and a runner counts them from
    ``metrics["n_rollouts"]`` until :attr:`done`; ``tell`` learns from their rewards and returns the core metrics
    (:data:`~ladips.learners.base.CORE_METRICS`: per-component arrays over the K components the
    step updated, "updated" meaning both its steps changed the component) and ``phase``
    ("components" or "weights"), ``iteration``, ``K`` (components after the step), ``added``,
    ``deleted``, ``removed``, ``trained`` (bool (K,)), ``context_kl``, ``context_entropy``,
    ``context_failed``, ``context_clipped`` (K,), ``weight_kl``, ``weight_entropy``,
    ``n_rollouts`` (rollouts of this step).
    """

    Params: ClassVar[type[HyperParameters]] = SVSLParams
    chooses_contexts: ClassVar[bool] = True
    """A learner whose ``ask`` returns contexts as well as parameters (a curriculum learner)."""
    STARVATION_PATIENCE: ClassVar[int] = 5
    """Iterations in a row with every trained component starved before a
    :class:`~ladips.learners.base.StarvationWarning`."""

    def __init__(
        self,
        policy: LocalExpertsPolicy,
        params: SVSLParams | None = None,
        *,
        start: ComponentStart | None = None,
        nonfinite: str = "raise",
        **overrides: Any,
    ) -> None:
        if not isinstance(policy, LocalExpertsPolicy):
            raise ValueError(f"policy must be a LocalExpertsPolicy, got {type(policy).__name__}")
        if params is None:
            params = SVSLParams()
        elif type(params) is not SVSLParams:
            raise ValueError(f"params must be a SVSLParams, got {type(params).__name__}")
        if nonfinite not in NONFINITE_CHOICES:
            raise ValueError(f"nonfinite must be one of {NONFINITE_CHOICES}, got {nonfinite!r}")
        p = params.replace(**overrides) if overrides else params
        assert isinstance(p, SVSLParams)
        self._check(p, policy, start)
        self._params, self._policy, self._start, self._nonfinite = p, policy, start, nonfinite
        K, dc, d = policy.n_components, policy.dim_context, policy.dim_theta
        self._n_buffer, self._n_later = sample_sizes(dc, d, p)
        self._min_ess = MIN_ESS if p.min_ess is None else p.min_ess
        self._buffers = [SampleBuffer.empty(dc, d) for _ in range(K)]
        self._warm = {"expert": np.ones((K, 2)), "context": np.ones((K, 2))}
        self._newest = np.arange(K)  # the components trained every iteration of this phase
        self.iteration = 0
        self._prepared = -1  # the iteration whose additions and deletions are done
        self._asked: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._events = {"added": 0, "deleted": 0}
        self._weight_data: dict[str, np.ndarray] | None = None
        self._all_starved = 0  # updates in a row with every trained component starved

    @staticmethod
    def _check(p: SVSLParams, policy: LocalExpertsPolicy, start: ComponentStart | None) -> None:
        for name in _INTEGER_PARAMS:
            if getattr(p, name) != int(getattr(p, name)):
                raise ValueError(f"{name} must be an integer, got {getattr(p, name)!r}")
        if p.beta < p.alpha:
            raise ValueError(f"beta must be ≥ alpha (the bound of §11.2), got {p.beta} < {p.alpha}")
        if p.context_std_min >= p.context_std_max:
            raise ValueError("context_std_min must be below context_std_max")
        if p.n_additions > 0:
            if not isinstance(start, ComponentStart):
                raise ValueError(
                    "start must be a ComponentStart when n_additions > 0 (e.g. the task's "
                    f"component_start), got {type(start).__name__}"
                )
            if p.start_candidates > 0 and start.context_bounds is None:
                raise ValueError(
                    "start_candidates > 0 needs a start with context_bounds (the box of the "
                    "candidate context means)"
                )
            shape = (policy.dim_theta, policy.dim_context + 1)
            if start.expert_shape != shape:
                raise ValueError(
                    f"start.expert_A must have experts of shape {shape}, got {start.expert_A.shape}"
                )
            if start.n_groups > 1 and p.remove_threshold > 0:
                raise ValueError(
                    f"remove_threshold must be 0 with a start of {start.n_groups} groups: a "
                    "component's group is its index mod G (the task reads it from the index, e.g. "
                    "table tennis's stroke), and removing a component renumbers the later ones"
                )
            if start.n_groups > 1 and not np.array_equal(
                policy.groups, np.arange(policy.n_components) % start.n_groups
            ):
                raise ValueError(
                    f"policy.groups must be the components' indices mod {start.n_groups} (the "
                    "start's groups), e.g. a policy from start.draw"
                )

    # ------------------------------------------------------------------ attributes

    @property
    def policy(self) -> LocalExpertsPolicy:
        """The current model (a new object after every change)."""
        return self._policy

    @property
    def params(self) -> SVSLParams:
        return self._params

    @property
    def nonfinite(self) -> str:
        return self._nonfinite

    @property
    def min_ess(self) -> float:
        return self._min_ess

    @property
    def n_buffer(self) -> int:
        """N_buf, the samples each component keeps."""
        return self._n_buffer

    def buffer(self, o: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of component o's buffered contexts (n, dc), thetas (n, dθ) and rewards (n,)."""
        b = self._buffers[o]
        return b.contexts.copy(), b.thetas.copy(), b.rewards.copy()

    def importance(self, o: int) -> np.ndarray:
        """The weights, mean one, of component o's buffered samples, shape (n,): balance-heuristic
        weights with ``balance_reuse`` = 1 (docs/algorithms.md §11.7), else ones, against the
        version of the component that drew the buffer's newest samples: the weights its last step
        learned from (a step always draws new samples first, so its weights are against the
        component it updates)."""
        return self._buffers[o].importance().copy()

    @property
    def n_component_iterations(self) -> int:
        """Iterations before the weight phase: T_c (n_additions + 1)."""
        p = self._params
        return int(p.iterations_per_component) * (int(p.n_additions) + 1)

    @property
    def n_iterations(self) -> int:
        """Iterations of the whole schedule."""
        return self.schedule_length(self._params)

    @staticmethod
    def schedule_length(params: SVSLParams) -> int:
        """Iterations of the schedule of ``params``, T_c (n_additions + 1) + T_w: the length of a
        runner's trial (a curriculum learner's, docs/experiments.md)."""
        T_c, n = int(params.iterations_per_component), int(params.n_additions)
        return T_c * (n + 1) + int(params.weight_iterations)

    @property
    def done(self) -> bool:
        """The schedule is complete: ``ask`` refuses to continue."""
        return self.iteration >= self.n_iterations

    @property
    def phase(self) -> str:
        """ "components" (adding and training components) or "weights" (learning π(o))."""
        return "components" if self.iteration < self.n_component_iterations else "weights"

    # ------------------------------------------------------------------ ask

    def ask(
        self, rng: np.random.Generator, *, return_components: bool = False
    ) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rollouts the schedule needs next, drawn from the model's own π(c|o), π(θ|c, o).

        The first ``ask`` of a phase also deletes the newest component (if bad) and adds one (from
        ``start``, with ``rng``); asking again before ``tell`` draws again from the same model.

        Returns
        -------
        contexts : array, shape (n, dc)
        thetas : array, shape (n, dθ)
        components : int array, shape (n,)
            Only with ``return_components=True``: the component each rollout is for.
        """
        rng = check_rng(rng)
        if self.done:
            raise ValueError(
                f"SVSL: the schedule of {self.n_iterations} iterations is complete (done); build a "
                "new learner to train further"
            )
        if self._prepared < self.iteration:
            self._prepare(rng)
            self._prepared = self.iteration
        counts = self._counts()
        comps = np.repeat(np.arange(self._policy.n_components), counts)
        contexts, _ = self._policy.sample_contexts(comps.shape[0], rng, components=comps)
        thetas, _ = self._policy.sample(contexts, rng, components=comps)
        self._asked = (contexts, thetas, comps)
        out = (contexts.copy(), thetas.copy())
        return (*out, comps.copy()) if return_components else out

    def _trained(self) -> np.ndarray:
        """bool (K,): the components this iteration updates."""
        K = self._policy.n_components
        if self.phase == "weights" or self.iteration % int(self._params.fine_tune_every) == 0:
            return np.ones(K, dtype=bool)
        trained = np.zeros(K, dtype=bool)
        trained[self._newest] = True
        return trained

    def _counts(self) -> np.ndarray:
        """Rollouts per component for this iteration."""
        if self.phase == "weights":
            first = self.iteration == self.n_component_iterations
            return np.full(self._policy.n_components, self._n_buffer if first else 0)
        sizes = np.array([b.n for b in self._buffers])
        counts = np.where(sizes == 0, self._n_buffer, self._n_later)
        return np.where(self._trained(), counts, 0)

    def _prepare(self, rng: np.random.Generator) -> None:
        """Deletion and addition at the start of a phase (docs/algorithms.md §11.6)."""
        T = int(self._params.iterations_per_component)
        i = self.iteration
        if i < self.n_component_iterations and i > 0 and i % T == 0:
            if self._bad_newest():
                self._keep(np.arange(self._policy.n_components - 1))
                self._events["deleted"] += 1
            assert self._start is not None
            M = int(self._params.start_candidates)
            added = (
                self._start.draw_uncovered(self._policy, M, rng)
                if M
                else self._start.draw(1, rng, first=self._policy.n_components)
            )
            self._policy = self._policy.append(added)  # π(o) uniform
            p = self._policy
            self._buffers.append(SampleBuffer.empty(p.dim_context, p.dim_theta))
            for key in self._warm:
                self._warm[key] = np.concatenate([self._warm[key], np.ones((1, 2))])
            self._newest = np.array([p.n_components - 1])
            self._events["added"] += 1
        elif i == self.n_component_iterations:
            for b in self._buffers:  # the weight phase draws one fresh buffer per component
                b.clear()

    def _bad_newest(self) -> bool:
        """The newest component's mean buffer reward is below ``delete_factor`` × the others'."""
        factor, K = self._params.delete_factor, self._policy.n_components
        if factor == 0 or K < 2 or self._buffers[-1].n == 0:
            return False
        others = [b.rewards.mean() for b in self._buffers[:-1] if b.n]
        return bool(others) and float(self._buffers[-1].rewards.mean()) < factor * float(
            np.mean(others)
        )

    def _keep(self, idx: np.ndarray) -> None:
        """Keep only the components ``idx`` (π(o) renormalised)."""
        self._policy = self._policy.select(idx)
        self._buffers = [self._buffers[k] for k in idx]
        self._warm = {key: w[idx] for key, w in self._warm.items()}
        self._newest = np.flatnonzero(np.isin(idx, self._newest))

    # ------------------------------------------------------------------ tell

    def tell(self, contexts: np.ndarray, thetas: np.ndarray, rewards: np.ndarray) -> dict[str, Any]:
        """Learn from the rewards of the last ``ask``'s rollouts; one iteration of the schedule.

        Parameters
        ----------
        contexts : array, shape (n, dc)
        thetas : array, shape (n, dθ)
            Exactly the last ``ask``'s.
        rewards : array, shape (n,)

        Returns
        -------
        metrics : dict
            The core metrics and SVSL's own (class docstring).
        """
        if self._asked is None:
            raise ValueError("tell must follow an ask: SVSL learns from the rollouts it chose")
        asked_c, asked_t, comps = self._asked
        n = comps.shape[0]
        contexts = check_array(contexts, "contexts", asked_c.shape)
        thetas = check_array(thetas, "thetas", asked_t.shape)
        if not (np.array_equal(contexts, asked_c) and np.array_equal(thetas, asked_t)):
            raise ValueError("contexts and thetas must be those of the last ask")
        rewards = check_array(rewards, "rewards", (n,), finite=self._nonfinite == "raise")
        check_reward_scale(rewards)
        keep = np.isfinite(rewards)
        track = bool(self._params.balance_reuse)
        for k in np.unique(comps):
            rows = keep & (comps == k)
            version = ComponentVersion.of(self._policy, k) if track else None
            self._buffers[k].push(
                contexts[rows], thetas[rows], rewards[rows], self._n_buffer, version
            )
        self._asked = None
        with _BLAS.limit(limits=1, user_api="blas"):
            metrics = self._step()
        self._all_starved = watch_starvation(
            self._all_starved,
            # over the components the iteration was to update (the starved are not "trained")
            {**metrics, "starved": metrics["starved"][metrics["trained"] | metrics["starved"]]},
            "SVSL",
            self.STARVATION_PATIENCE,
            stacklevel=3,
        )
        metrics.update(
            n_rollouts=n,
            dropped=int(n - keep.sum()),
            **self._events,
        )
        self._events = {"added": 0, "deleted": 0}
        self.iteration += 1
        metrics["removed"] = self._remove() if self.done else 0
        metrics["K"] = self._policy.n_components
        return metrics

    def _remove(self) -> int:
        """Remove the components with π(o) ≤ ``remove_threshold`` (none if that is every one)."""
        keep = self._policy.weights > self._params.remove_threshold
        if keep.all() or not keep.any():
            return 0
        self._keep(np.flatnonzero(keep))
        return int((~keep).sum())

    def _step(self) -> dict[str, Any]:
        old = self._policy
        K = old.n_components
        trained = self._trained()
        context = {"context_failed": np.zeros(K, bool), "context_clipped": np.zeros(K, bool)}
        expert = {k: np.zeros(K, bool) for k in ("starved", "failed", "updated")}
        weight_failed = False
        gatings: tuple[np.ndarray, np.ndarray] | None = None
        importance = [b.importance() for b in self._buffers]  # computed once per push
        ess = np.array([b.ess for b in self._buffers])
        if self.phase == "weights":
            new = self._weight_step()
            weight_failed = new is None
            self._policy = old if new is None else new
            assert self._weight_data is not None
            log_context = self._weight_data["log_context"]
            # on all buffers, in order: the rows of the weight phase's data
            gatings = (
                log_softmax(old.log_weights + log_context, axis=1),
                log_softmax(self._policy.log_weights + log_context, axis=1),
            )
        else:
            expert["starved"] = (ess < self._min_ess) & trained
            trained &= ~expert["starved"]
            densities = self._densities(old, trained)
            mean, cov, context, gate_old = self._context_steps(old, trained, densities, importance)
            self._policy, steps, gate_new = self._expert_steps(
                old, trained, densities, (mean, cov, context["context_failed"]), importance
            )
            context["context_clipped"] &= ~steps["failed"]  # a taken-back step was not clipped
            expert.update(steps)
            gatings = None if gate_old is None or gate_new is None else (gate_old, gate_new)
        return self._metrics(old, trained, expert, context, weight_failed, gatings, importance, ess)

    # ------------------------------------------------------------------ the three steps

    def _densities(
        self, policy: LocalExpertsPolicy, trained: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]] | None:
        """On the buffers of the trained components, in order: their contexts (N, dc),
        log π(c_i|o) and log π(θ_i|c_i, o) (N, K), and the rows of each (None if none is
        trained). The experts do not change before the last use of these in an iteration."""
        comps = np.flatnonzero(trained)
        if comps.size == 0:
            return None
        c = np.concatenate([self._buffers[o].contexts for o in comps])
        t = np.concatenate([self._buffers[o].thetas for o in comps])
        ends = np.cumsum([self._buffers[o].n for o in comps])
        rows = np.split(np.arange(c.shape[0]), ends[:-1])
        return c, policy.context_log_probs(c), policy.component_log_probs(c, t), rows

    @staticmethod
    def _auxiliaries(
        log_weights: np.ndarray,
        trained: np.ndarray,
        densities: tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]] | None,
        contexts: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> tuple[dict[int, tuple[np.ndarray, np.ndarray]], np.ndarray | None]:
        """o -> (log π̃(o|c_i, θ_i), log π̃(o|c_i)) on component o's buffer, for the trained o,
        and the gating log π̃(·|c_i) (N, K) on their buffers (None if none is trained).

        ``densities``: :meth:`_densities`; ``contexts`` = (means (K, dc), covariances
        (K, dc, dc), changed bool (K,)): context distributions that replace the policy's where
        ``changed`` (the context steps' results, without building a new policy).
        """
        if densities is None:
            return {}, None
        c, log_context, log_expert, rows = densities
        if contexts is not None:
            log_context = log_context.copy()
            ones = np.ones((c.shape[0], 1))
            for o in np.flatnonzero(contexts[2]):
                log_context[:, o] = gaussian_log_density(
                    c, ones, contexts[0][o][:, None], contexts[1][o]
                )
        log_gate = log_weights + log_context
        log_gate -= logsumexp(log_gate, axis=1, keepdims=True)
        joint = log_gate + log_expert
        log_resp = joint - logsumexp(joint, axis=1, keepdims=True)
        out = {}
        for o, r in zip(np.flatnonzero(trained), rows, strict=True):
            out[int(o)] = (log_resp[r, o], log_gate[r, o])
        return out, log_gate

    def _context_steps(
        self,
        policy: LocalExpertsPolicy,
        trained: np.ndarray,
        densities: tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]] | None,
        importance: list[np.ndarray],
    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray | None]:
        """The context steps of the ``trained`` components, on their buffers with the weights
        ``importance``: new means (K, dc), covariances (K, dc, dc), ``context_failed`` and
        ``context_clipped``, and the old gating on the trained buffers (:meth:`_auxiliaries`)."""
        p = self._params
        K = policy.n_components
        mean, cov = policy.context_mean.copy(), policy.context_cov.copy()
        failed, clipped = np.zeros(K, bool), np.zeros(K, bool)
        h_expert, h_context = policy.component_entropy(), policy.context_entropy()
        auxiliaries, gating = self._auxiliaries(policy.log_weights, trained, densities)
        for o, (log_resp, log_gate) in auxiliaries.items():
            b = self._buffers[o]
            targets = (
                b.rewards
                + p.alpha * log_resp
                + p.alpha * h_expert[o]
                + (p.beta - p.alpha) * log_gate
            )
            result = more_step(
                mean[o][:, None],
                policy.context_cholesky[o],
                b.contexts,
                targets,
                np.ones((b.n, 1)),
                kl_bound=p.context_kl,
                entropy_bound=self._entropy_bound(h_context[o]),
                bonus=p.beta,
                ridge=p.ridge,
                tol=p.tol,
                warm=self._warm["context"][o],
                weights=importance[o],
            )
            if result is None:
                failed[o] = True
                continue
            (m_new, S_new), self._warm["context"][o] = result
            mean[o] = m_new[:, 0]
            cov[o], clipped[o] = clip_covariance(
                mean[o],
                S_new,
                (policy.context_mean[o], policy.context_precision[o], policy.logdet_context_cov[o]),
                std_range=(p.context_std_min, p.context_std_max),
                kl_bound=p.context_kl,
                entropy_bound=self._entropy_bound(h_context[o]),
                tol=p.tol,
            )
        return mean, cov, {"context_failed": failed, "context_clipped": clipped}, gating

    def _entropy_bound(self, entropy: float) -> float:
        p = self._params
        return p.entropy_floor + p.entropy_keep * (entropy - p.entropy_floor)

    def _expert_steps(
        self,
        policy: LocalExpertsPolicy,
        trained: np.ndarray,
        densities: tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]] | None,
        contexts: tuple[np.ndarray, np.ndarray, np.ndarray],
        importance: list[np.ndarray],
    ) -> tuple[LocalExpertsPolicy, dict[str, np.ndarray], np.ndarray | None]:
        """The expert steps of the ``trained`` components whose context step succeeded, the
        auxiliaries from the policy with the new ``contexts`` = (means, covariances,
        ``context_failed``) (:meth:`_auxiliaries`), on the buffers with the weights
        ``importance``. A component is updated as a whole: where either step failed it keeps its
        old context distribution and expert. Returns the new policy, ``failed`` and ``updated``,
        and the new gating on the trained buffers (None if a failed expert step took back a
        context step)."""
        p = self._params
        A, cov = policy.A.copy(), policy.cov.copy()
        failed = trained & contexts[2]
        changed = trained & ~failed
        entropy = policy.component_entropy()
        auxiliaries, gating = self._auxiliaries(
            policy.log_weights, trained, densities, (contexts[0], contexts[1], changed)
        )
        for o, (log_resp, _) in auxiliaries.items():
            if failed[o]:
                continue
            b = self._buffers[o]
            result = more_step(
                A[o],
                policy.cholesky[o],
                np.concatenate([b.thetas, b.contexts], axis=1),
                b.rewards + p.alpha * log_resp,
                linear_features(b.contexts),
                kl_bound=p.expert_kl,
                entropy_bound=self._entropy_bound(entropy[o]),
                bonus=p.alpha,
                ridge=p.ridge,
                tol=p.tol,
                warm=self._warm["expert"][o],
                weights=importance[o],
            )
            if result is None:
                failed[o] = True
                continue
            (A[o], cov[o]), self._warm["expert"][o] = result
        updated = trained & ~failed
        mean, context_cov = contexts[0].copy(), contexts[1].copy()
        taken_back = failed & ~contexts[2]  # the context step succeeded, the expert step failed
        mean[taken_back] = policy.context_mean[taken_back]
        context_cov[taken_back] = policy.context_cov[taken_back]
        new = policy.replace(A=A, cov=cov, context_mean=mean, context_cov=context_cov)
        return new, {"failed": failed, "updated": updated}, None if taken_back.any() else gating

    def _weight_step(self) -> LocalExpertsPolicy | None:
        """One KL-bounded step on π(o); None if it failed."""
        p, policy = self._params, self._policy
        data = self._weight_data
        if data is None:
            owner = np.repeat(np.arange(policy.n_components), [b.n for b in self._buffers])
            data = self._weight_data = weight_phase_data(
                policy,
                np.concatenate([b.contexts for b in self._buffers]),
                np.concatenate([b.thetas for b in self._buffers]),
                np.concatenate([b.rewards for b in self._buffers]),
                owner,
            )
        r = weight_rewards(policy.log_weights, data, alpha=p.alpha, beta=p.beta)
        log_w = categorical_step(
            policy.log_weights,
            r,
            kl_bound=p.weight_kl,
            entropy_bound=p.weight_entropy_keep * policy.weight_entropy(),
            bonus=p.beta,
            tol=p.tol,
        )
        return None if log_w is None else policy.replace(log_weights=log_w)

    # ------------------------------------------------------------------ metrics

    def _metrics(
        self,
        old: LocalExpertsPolicy,
        trained: np.ndarray,
        expert: dict[str, np.ndarray],
        context: dict[str, np.ndarray],
        weight_failed: bool,
        gatings: tuple[np.ndarray, np.ndarray] | None,
        importance: list[np.ndarray],
        ess: np.ndarray,
    ) -> dict[str, Any]:
        """The metrics over the trained buffers (all buffers if none is trained); ``gatings``:
        the old and new gating on the trained buffers, where the steps computed them;
        ``importance`` and ``ess``: the buffers' weights and their ESS (K,)."""
        new = self._policy
        K = old.n_components
        rows = [k for k in range(K) if self._buffers[k].n and trained[k]] or range(K)
        c = np.concatenate([self._buffers[k].contexts for k in rows])
        owner = np.repeat(np.arange(K)[list(rows)], [self._buffers[k].n for k in rows])
        w = np.zeros((c.shape[0], K))
        # each expert's KL over its own buffer, with the weights its step used
        w[np.arange(c.shape[0]), owner] = np.concatenate([importance[k] for k in rows])
        if gatings is None:
            gatings = (old.gating_log_probs(c), new.gating_log_probs(c))
        gating_kl, gating_entropy = gating_kl_and_entropy(gatings[1], gatings[0])
        n_samples = int(sum(self._buffers[k].n for k in rows))
        return {
            "updated": expert["updated"],
            "starved": expert["starved"],
            "failed": expert["failed"] & ~expert["starved"],
            "kl": np.zeros(K) if self.phase == "weights" else new.component_kl(old, c, w),
            "entropy": new.component_entropy(),
            "ess": ess,
            "gating_kl": gating_kl,
            "gating_entropy": gating_entropy,
            "gating_failed": weight_failed,
            "n_samples": n_samples,
            "reuse_ess": float(ess[list(rows)].sum()),
            "phase": "components" if self.iteration < self.n_component_iterations else "weights",
            "iteration": self.iteration,
            "trained": trained,
            "context_kl": new.context_kl(old),
            "context_entropy": new.context_entropy(),
            **context,
            "weight_kl": new.weight_kl(old),
            "weight_entropy": new.weight_entropy(),
        }
