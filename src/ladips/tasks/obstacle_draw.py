"""The obstacle reacher's figure: a learned library of arm postures over the target box.

:func:`draw_policy` draws, for a final policy of :class:`~ladips.tasks.obstacle.PlanarObstacle`,
the obstacles (grey), the box of targets (dashed), and per component in its own colour its arm
postures — the expert's mean θ at a few targets — with those targets as dots. For SVSL's
:class:`~ladips.policy.local_experts.LocalExpertsPolicy` the targets are drawn from the
component's own context distribution π(c|o), whose 2-σ ellipse (the component's region) is
drawn too; for a :class:`~ladips.policy.mixture.GaussianMixturePolicy` they are the targets among
uniform ones in the box that its gating gives most to the component. :func:`draw_figures` is what
``ladips reproduce`` calls (:class:`~ladips.tasks.protocol.DrawsFigures`).

matplotlib's object-oriented API only (no pyplot state, Agg canvas); the file is written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .._io import atomic_write_figure
from .._validation import check_count, check_rng
from ..policy import GaussianMixturePolicy
from ..policy.local_experts import LocalExpertsPolicy


class _Reacher(Protocol):
    """What the figure reads of :class:`~ladips.tasks.obstacle.PlanarObstacle` (a protocol, so
    that this module does not import the task that imports it)."""

    dim_context: int
    dim_theta: int
    link_length: float
    obstacles: np.ndarray
    context_bounds: np.ndarray

    def sample_contexts(self, n: int, rng: np.random.Generator) -> np.ndarray: ...

    def joint_positions(self, thetas: np.ndarray) -> np.ndarray: ...


__all__ = ["component_targets", "draw_figures", "draw_policy", "policy_figure"]

_CANDIDATES = 2000
"""Uniform targets among which a softmax-gated mixture's components take theirs."""


def component_targets(
    task: _Reacher,
    policy: GaussianMixturePolicy | LocalExpertsPolicy,
    n: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """``n`` targets per component, shape (K, n, 2): drawn from π(c|o) for a
    LocalExpertsPolicy, else the n of 2,000 uniform targets of largest gating probability π(o|c)."""
    n, rng = check_count(n, "n"), check_rng(rng)
    K = policy.n_components
    if isinstance(policy, LocalExpertsPolicy):
        comps = np.repeat(np.arange(K), n)
        contexts, _ = policy.sample_contexts(K * n, rng, components=comps)
        return contexts.reshape(K, n, 2)
    candidates = task.sample_contexts(_CANDIDATES, rng)
    best = np.argsort(-policy.gating_probs(candidates), axis=0, kind="stable")[:n]  # (n, K)
    return candidates[best.T]


def _extent(
    task: _Reacher, policy: GaussianMixturePolicy | LocalExpertsPolicy, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The corners (2,), (2,) of the view: everything drawn (arms, obstacles, the target box and
    the 2σ context regions) and a margin of half a link."""
    corners = [points.reshape(-1, 2), task.context_bounds, task.obstacles.reshape(-1, 2)]
    if isinstance(policy, LocalExpertsPolicy):
        half = 2.0 * np.sqrt(np.diagonal(policy.context_cov, axis1=1, axis2=2))
        corners += [policy.context_mean - half, policy.context_mean + half]
    every = np.concatenate(corners)
    margin = 0.5 * task.link_length
    return every.min(axis=0) - margin, every.max(axis=0) + margin


def policy_figure(
    task: _Reacher,
    policy: GaussianMixturePolicy | LocalExpertsPolicy,
    rng: np.random.Generator,
    *,
    postures: int = 3,
    title: str = "",
) -> Any:
    """The figure of :func:`draw_policy` (a matplotlib ``Figure`` on an Agg canvas).

    Its one axes holds ``M + 1`` rectangles (obstacles, box), one ellipse per component for a
    LocalExpertsPolicy, ``K · postures`` arm lines and ``K`` target scatters.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse, Rectangle

    postures = check_count(postures, "postures")
    if (policy.dim_context, policy.dim_theta) != (task.dim_context, task.dim_theta):
        raise ValueError(
            f"policy has dc = {policy.dim_context}, dθ = {policy.dim_theta}; the task "
            f"{task.dim_context}, {task.dim_theta}"
        )
    K = policy.n_components
    targets = component_targets(task, policy, postures, rng)  # (K, n, 2)
    means = policy.means(targets.reshape(-1, 2))  # (K n, K, dθ)
    thetas = means[np.arange(K * postures), np.repeat(np.arange(K), postures)]
    points = task.joint_positions(thetas).reshape(K, postures, -1, 2)
    view_low, view_high = _extent(task, policy, points)
    width, height = view_high - view_low
    fig = Figure(figsize=(float(np.clip(5.6 * width / height + 1.2, 4.5, 9.0)), 6.4))
    ax = fig.add_subplot()
    for low, high in task.obstacles:
        ax.add_patch(Rectangle(tuple(low), *(high - low), facecolor="0.6", edgecolor="0.3"))
    low, high = task.context_bounds
    ax.add_patch(Rectangle(tuple(low), *(high - low), fill=False, linestyle="--", edgecolor="k"))
    for k in range(K):
        colour = _colour(k, K)
        if isinstance(policy, LocalExpertsPolicy):
            ax.add_patch(_ellipse(Ellipse, policy.context_mean[k], policy.context_cov[k], colour))
        for arm in points[k]:
            ax.plot(arm[:, 0], arm[:, 1], "-", color=colour, lw=1.0, alpha=0.8)
        ax.scatter(targets[k, :, 0], targets[k, :, 1], s=10, color=colour, zorder=3)
    ax.set_xlim(view_low[0], view_high[0])
    ax.set_ylim(view_low[1], view_high[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    kind = "context regions (2σ), " if isinstance(policy, LocalExpertsPolicy) else ""
    head = f"{title}\n" if title else ""  # the caller's title on a line of its own
    ax.set_title(f"{head}{K} components, {kind}expert means", fontsize=9)
    fig.tight_layout()
    return fig


def draw_policy(
    task: _Reacher,
    policy: GaussianMixturePolicy | LocalExpertsPolicy,
    path: str | os.PathLike,
    rng: np.random.Generator,
    *,
    postures: int = 3,
    title: str = "",
) -> Path:
    """Draw the obstacles, the target box and each component's postures into the PNG ``path``.

    Parameters
    ----------
    task : PlanarObstacle
    policy : LocalExpertsPolicy or GaussianMixturePolicy
        Of the task's dimensions (dc = 2, dθ = links).
    path : path
        The PNG file written.
    rng : numpy.random.Generator
        Draws the targets (:func:`component_targets`).
    postures : int
        Postures per component (≥ 1).
    title : str
        Names the policy shown (e.g. its learner and trial).

    Returns
    -------
    path : Path
    """
    fig = policy_figure(task, policy, rng, postures=postures, title=title)
    return atomic_write_figure(path, fig, format="png", dpi=110)


def draw_figures(
    task: _Reacher,
    policy: GaussianMixturePolicy | LocalExpertsPolicy,
    out: str | os.PathLike,
    rng: np.random.Generator,
    *,
    prefix: str = "",
    animate: bool = True,
    title: str = "",
) -> list[Path]:
    """Write ``<prefix>obstacle.png`` (:func:`draw_policy`) into folder ``out`` and return its
    path (``animate`` is accepted and ignored: the task has no animation)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return [draw_policy(task, policy, out / f"{prefix}obstacle.png", rng, title=title)]


def _colour(k: int, K: int) -> Any:
    from matplotlib import colormaps

    return colormaps["tab20" if K > 10 else "tab10"](k % 20)


def _ellipse(ellipse: Any, mean: np.ndarray, cov: np.ndarray, colour: Any) -> Any:
    """The 2-σ ellipse of N(mean, cov) (2-D)."""
    lam, V = np.linalg.eigh(cov)
    minor, major = 4.0 * np.sqrt(np.maximum(lam, 0.0))  # eigh: ascending
    angle = float(np.degrees(np.arctan2(V[1, 1], V[0, 1])))  # of the major axis
    return ellipse(
        tuple(mean), width=major, height=minor, angle=angle, fill=False, edgecolor=colour, lw=1.5
    )
