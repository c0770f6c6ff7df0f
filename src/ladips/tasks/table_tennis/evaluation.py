"""Evaluation, summary and scene of the table tennis task (the experiment runner's protocols).

:class:`~ladips.tasks.table_tennis.task.TableTennis` implements the optional protocols of
:mod:`ladips.tasks.protocol` through the functions of this module:

* :func:`evaluate_subpolicies` (``EvaluatesSubpolicies``) — every iteration, ``n_per_component``
  rollouts of every sub-policy on contexts from the task's distribution (``reward`` (K,), the
  best-sub-policy curve) and ``MIXTURE_FACTOR · K · n_per_component`` rollouts of the policy as it
  plays (the gating chooses the sub-policy): ``policy_reward`` (the average reward, paper Fig. 2
  right), ``landed`` and ``hit`` (shares of those balls), and per sub-policy, over the balls it
  played: ``sub_share``, ``sub_hit_rate``, ``sub_landing_rate`` (K,), ``landing_mean`` (K, 2) and
  ``target_share`` (K, P) — the share of its balls that land within ``reach_radius`` of each target;
* :func:`summary_metrics` (``ReportsSummary``) — the results table's columns: final reward, hit and
  landing rates, and per target the number of active sub-policies that *reach* it (at least
  ``reach_share`` of their balls land within ``reach_radius`` of it), the number of targets reached,
  and how far the base travels in the learned strokes (over the whole arrival range, and where
  the gating chooses each sub-policy) compared with the demonstrations;
* :func:`scene` (``DrawsScene``) — the top view: table, net, targets and the ball's path of every
  sub-policy's mean stroke at the context it is most responsible for.

A sub-policy is evaluated where the gating sends it balls: its rollouts among the policy's own, not
on the whole context range (a sub-policy that only plays balls to the forehand side would miss most
balls to the backhand side, which it never gets).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..._validation import check_count
from ...policy import GaussianMixturePolicy
from ...policy.local_experts import as_mixture, policy_from_arrays
from ..protocol import Scene, SummaryMetric
from .model import TableTennisModel

__all__ = [
    "MIXTURE_FACTOR",
    "TARGET_NAMES",
    "base_travel",
    "evaluate_subpolicies",
    "per_subpolicy",
    "reached_targets",
    "scene",
    "summary_metrics",
    "travel_metrics",
]

MIXTURE_FACTOR = 3
"""Rollouts of the whole policy per evaluation: ``MIXTURE_FACTOR · K · n_per_component``."""

TARGET_NAMES = ("left corner", "right corner", "centre")
"""Names of the default targets (:data:`~ladips.tasks.table_tennis.task.TARGETS`) in the table."""


def per_subpolicy(
    task: TableTennisModel, components: np.ndarray, details: Mapping[str, np.ndarray], K: int
) -> dict[str, np.ndarray]:
    """Per-sub-policy statistics of rollouts with their sub-policy indices.

    Parameters
    ----------
    task : TableTennis
    components : int array, shape (n,)
    details : mapping
        :meth:`~.task.TableTennis.evaluate_details` of the rollouts.
    K : int

    Returns
    -------
    stats : dict
        ``count`` (K,), ``sub_hit_rate`` and ``sub_landing_rate`` (K,), ``landing_mean`` (K, 2),
        ``target_share`` (K, P) (NaN for a sub-policy without rollouts).
    """
    components = np.asarray(components, dtype=np.int64)
    count = np.bincount(components, minlength=K).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        hit = np.bincount(components, weights=details["hit"], minlength=K) / count
        landed = details["landed"]
        landing_rate = np.bincount(components, weights=landed, minlength=K) / count
        xy = np.where(landed[:, None], details["landing"], 0.0)
        n_landed = np.bincount(components, weights=landed, minlength=K)
        landing_mean = np.stack(
            [np.bincount(components, weights=xy[:, a], minlength=K) / n_landed for a in (0, 1)],
            axis=1,
        )
        dist = np.linalg.norm(np.nan_to_num(details["landing"])[:, None] - task.targets, axis=2)
        near = landed[:, None] & (dist <= task.reach_radius)  # (n, P)
        one_hot = components[:, None] == np.arange(K)  # (n, K)
        target_share = (one_hot.T.astype(float) @ near) / count[:, None]
    return {
        "count": count,
        "sub_hit_rate": hit,
        "sub_landing_rate": landing_rate,
        "landing_mean": landing_mean,
        "target_share": target_share,
    }


def evaluate_subpolicies(
    task: TableTennisModel,
    policy: GaussianMixturePolicy,
    rng: np.random.Generator,
    n_per_component: int = 10,
) -> dict[str, Any]:
    """Evaluation rollouts (see the module docstring); all randomness from ``rng``.

    Returns
    -------
    metrics : dict
        ``reward`` (K,), ``policy_reward``, ``landed``, ``hit`` (floats), ``sub_share``,
        ``sub_hit_rate``, ``sub_landing_rate`` (K,), ``landing_mean`` (K, 2), ``target_share``
        (K, P).
    """
    n = check_count(n_per_component, "n_per_component")
    K = policy.n_components
    comp = np.repeat(np.arange(K), n)
    contexts = task.sample_contexts(comp.size, rng)
    thetas, _ = policy.sample(contexts, rng, components=comp)
    reward = task.evaluate(contexts, thetas, comp).reshape(K, n).mean(axis=1)
    m = MIXTURE_FACTOR * K * n
    contexts = task.sample_contexts(m, rng)
    thetas, chosen = policy.sample(contexts, rng)
    rewards, details = task.evaluate_details(contexts, thetas, chosen)
    stats = per_subpolicy(task, chosen, details, K)
    return {
        "reward": reward,
        "policy_reward": float(rewards.mean()),
        "landed": float(details["landed"].mean()),
        "hit": float(details["hit"].mean()),
        "sub_share": stats["count"] / m,
        "sub_hit_rate": stats["sub_hit_rate"],
        "sub_landing_rate": stats["sub_landing_rate"],
        "landing_mean": stats["landing_mean"],
        "target_share": stats["target_share"],
    }


def reached_targets(
    task: TableTennisModel, target_share: np.ndarray, active: np.ndarray
) -> np.ndarray:
    """Which active sub-policies reach which target: at least ``task.reach_share`` of their balls
    land within ``task.reach_radius`` of it, bool array (K, P)."""
    share = np.nan_to_num(np.asarray(target_share, dtype=float))
    return (share >= task.reach_share) & np.asarray(active, dtype=bool)[:, None]


def _arrival_grid(task: TableTennisModel, n: int = 9) -> np.ndarray:
    u = np.linspace(-1.0, 1.0, n)[:, None] * np.array([1.0, 0.0, 0.0])
    return task.contexts_at(task.racket_start + u * task.arrival_range)


def base_travel(task: TableTennisModel, thetas: np.ndarray, components: np.ndarray) -> np.ndarray:
    """Largest distance of the base from its start during each stroke (m), shape (n,)."""
    q, _ = task.joint_trajectories(thetas, components)
    return np.linalg.norm(q[:, :, :3] - q[:, :1, :3], axis=2).max(axis=1)


CHOSEN_GRID = 201
"""Arrival points of ``base_travel_chosen`` (:func:`travel_metrics`)."""


def _chosen_travel(task: TableTennisModel, policy: GaussianMixturePolicy, m: int) -> float:
    """(1/m) Σ_i Σ_j π(j | x_i) b_j(x_i) over m arrival points, the mean strokes' base travel."""
    contexts = _arrival_grid(task, m)
    means = policy.means(contexts)  # (m, K, 9)
    K = means.shape[1]
    every = base_travel(task, means.reshape(-1, 9), np.tile(np.arange(K), m)).reshape(m, K)
    return float(np.sum(policy.gating_probs(contexts) * every, axis=1).mean())


def travel_metrics(
    task: TableTennisModel, policy: GaussianMixturePolicy, active: np.ndarray
) -> dict[str, SummaryMetric]:
    """How far the base travels: ``base_travel``, ``base_travel_chosen`` and ``base_travel_demo``
    (m; deterministic, means only).

    With the mean stroke θ̄_j(x) of sub-policy j, its base travel b_j(x) (:func:`base_travel`) and
    the arrival points x_1..x_m spread evenly over the arrival range:

    * ``base_travel`` = mean over the active j and all x_i of b_j(x_i), m = 9 — every active
      sub-policy over the whole range, also where the gating never chooses it;
    * ``base_travel_chosen`` = (1/m) Σ_i Σ_j π(j | x_i) b_j(x_i), m = 201 — the travel of the
      stroke the policy plays, each sub-policy weighted by the gating where it is chosen (a fine
      grid: the gating can switch between neighbouring points of a coarse one);
    * ``base_travel_demo`` = the demonstrations' travel at the nominal arrival point.
    """
    contexts = _arrival_grid(task)
    means = policy.means(contexts)  # (m, K, 9)
    m = means.shape[0]
    js = np.flatnonzero(active)
    if js.size:  # the active sub-policies' strokes, as one batch in (x_i, j) order
        thetas = means[:, js].reshape(-1, 9)
        travel = float(base_travel(task, thetas, np.tile(js, m)).mean())
    else:
        travel = float("nan")
    chosen = _chosen_travel(task, policy, CHOSEN_GRID)
    goals = np.stack([s.goal for s in task.strokes])
    demo = float(base_travel(task, goals, np.arange(len(task.strokes))).mean())
    return {
        "base_travel": SummaryMetric("base travel of the strokes [m]", travel, ".3f"),
        "base_travel_chosen": SummaryMetric(
            "base travel where chosen (gating-weighted) [m]", chosen, ".3f"
        ),
        "base_travel_demo": SummaryMetric("base travel, demonstrations [m]", demo, ".3f"),
    }


def summary_metrics(
    task: TableTennisModel, arrays: Mapping[str, np.ndarray]
) -> dict[str, SummaryMetric]:
    """The results table's table tennis columns from a finished trial's arrays (last iteration).

    ``reward`` (average reward of the policy), ``hit`` and ``landed`` (shares of its balls), per
    target ``target_<k>`` (active sub-policies that reach target k, :func:`reached_targets`),
    ``targets`` (targets reached by some active sub-policy) and the base travel of
    :func:`travel_metrics`.
    """
    active = np.asarray(arrays["final_active"], dtype=bool)
    reached = reached_targets(task, arrays["target_share"][-1], active)
    P = task.targets.shape[0]
    names = TARGET_NAMES if len(TARGET_NAMES) == P else tuple(f"target {k}" for k in range(P))
    r = task.reach_radius
    out = {
        "reward": SummaryMetric("final average reward", float(arrays["policy_reward"][-1]), ".3f"),
        "hit": SummaryMetric("hit rate", float(arrays["hit"][-1]), ".2f"),
        "landed": SummaryMetric("landing rate", float(arrays["landed"][-1]), ".2f"),
    }
    for k in range(P):
        out[f"target_{k}"] = SummaryMetric(
            f"sub-policies landing ≥ {task.reach_share:.0%} of their balls ≤ {r:g} m of {names[k]}",
            float(reached[:, k].sum()),
            ".2g",
        )
    out["targets"] = SummaryMetric(
        f"targets reached (of {P})", float(reached.any(axis=0).sum()), ".2g"
    )
    final = as_mixture(policy_from_arrays(arrays, "policy_"))
    out.update(travel_metrics(task, final, active))
    return out


def scene(
    task: TableTennisModel,
    policy: GaussianMixturePolicy,
    rng: np.random.Generator,
    n_per_component: int = 10,
) -> Scene:
    """Top view (x, y): the table with the net, the targets (the centre one last, red) with circles
    of ``reach_radius``, and per sub-policy the ball's path when it plays its mean stroke at the
    context (of ``MIXTURE_FACTOR · K · n_per_component`` drawn) it is most responsible for; the
    incoming ball of a miss is cut where it leaves the scene (y < −2.2 m)."""
    n = check_count(n_per_component, "n_per_component")
    K = policy.n_components
    contexts = task.sample_contexts(MIXTURE_FACTOR * K * n, rng)
    best = np.argmax(policy.gating_probs(contexts), axis=0)  # (K,)
    x = contexts[best]
    thetas = policy.means(x)[np.arange(K), np.arange(K)]
    _, details = task.evaluate_details(x, thetas, np.arange(K), paths=True)
    path = details["ball_path"][:, :, :2].copy()
    out = path[:, :, 1] < -2.2
    first = np.where(out.any(axis=1), np.argmax(out, axis=1), path.shape[1] - 1)
    idx = np.minimum(np.arange(path.shape[1])[None, :], first[:, None])
    path = np.take_along_axis(path, idx[..., None], axis=1)
    ph = task.ball
    hw, hl = ph.table_width / 2, ph.table_length / 2
    outline = np.array(
        [[-hw, 0], [-hw, -hl], [hw, -hl], [hw, hl], [-hw, hl], [-hw, 0], [hw, 0]], dtype=float
    )
    key = {
        "outline": "table and net (y = 0); the robot plays from y < 0",
        "paths": "ball's path, a colour per sub-policy (its mean stroke at its likeliest ball)",
        "targets": "target",
        "last_target": "centre target",
        "circles": f"{task.reach_radius:g} m around a target: a sub-policy reaches it when "
        f"{task.reach_share:.0%} of its balls land inside",
    }
    return Scene(path, outline, task.targets, task.reach_radius, "m", key=key)
