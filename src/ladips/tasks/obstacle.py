r"""SVSL's planar obstacle reacher (docs/tasks.md §7; docs/algorithms.md §11.8).

A planar arm of 10 unit links is based at the origin; θ holds its relative joint angles, so link k
points at the absolute angle φ_k = θ_1 + … + θ_k and the end effector is
ee(θ) = Σ_k l (cos φ_k, sin φ_k). The context is a target c = (x, y) in the box [4.5, 7] × [−6, 6]
(:attr:`PlanarObstacle.context_bounds`); three axis-aligned rectangles stand between the base and the
targets. The reward of one rollout is

.. math::

    r(c, θ) = -2\,\|ee(θ) - c\|^2 - \|\operatorname{wrap}(θ_{2:})\|^2
              - 3\,[\text{a link crosses an obstacle edge}] - 10\,[c \notin \text{box}],

with wrap(a) = ((a + π) mod 2π) − π ∈ [−π, π) (:func:`wrap_angle`; the base angle θ_1 is not
regularised). A link crosses an edge if the closed link segment and the closed edge segment
intersect; as the base lies outside every obstacle, this is the same as the arm touching an
obstacle. The penalty for a target outside the box is paid once (whichever coordinates are outside,
and however far: a bound itself is inside); it matters only for learners that choose their own
training contexts.

This is the task of the authors' code (``Onur4229/SVSL_LMOE``,
``contextual_environments/PlanarRobotObstacle_2dim_ctxt.py``, ``create_env``), computed in their
order of floating-point operations and with their crossing test (ε = 1e-15 in its denominators).
The test distribution is uniform in the box, and a rollout succeeds if the end effector ends within
0.1 of the target without a collision (:meth:`PlanarObstacle.success`;
:meth:`PlanarObstacle.test_performance` measures a policy as it plays).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .._validation import check_array, check_count, check_positive, check_rng
from ..policy import GaussianMixturePolicy
from ..policy.local_experts import ComponentStart, LocalExpertsPolicy
from . import obstacle_draw as _draw
from .protocol import SummaryMetric, outside_bounds

__all__ = [
    "CONTEXT_BOUNDS",
    "OBSTACLES",
    "SUCCESS_DISTANCE",
    "PlanarObstacle",
    "wrap_angle",
]

OBSTACLES = (
    ((2.5, -0.5), (3.3, 0.5)),
    ((2.7, -3.5), (3.5, -2.5)),
    ((3.0, 2.5), (3.8, 3.5)),
)
"""The authors' three rectangles, each ((x_min, y_min), (x_max, y_max))."""

CONTEXT_BOUNDS = ((4.5, -6.0), (7.0, 6.0))
"""The box of targets, ((x_min, y_min), (x_max, y_max))."""

SUCCESS_DISTANCE = 0.1
"""A rollout succeeds if its end effector is closer than this to the target, without a collision."""

_EPS = 1e-15
"""Added to the denominators of the crossing test, as the authors do (a link parallel to an edge
then gives a parameter far outside [0, 1] instead of a division by zero)."""


def wrap_angle(angles: np.ndarray) -> np.ndarray:
    """((a + π) mod 2π) − π elementwise: angles wrapped into [−π, π)."""
    return ((angles + np.pi) % (2 * np.pi)) - np.pi


_MARGIN = 1e-9
"""Slack of the bounding-box screen in :func:`_crosses`, relative to the size of the scene (far
above the rounding and the ε of the crossing test)."""


def _crosses(points: np.ndarray, low: np.ndarray, high: np.ndarray, slack: float) -> np.ndarray:
    """Whether a link of each arm meets an edge of an obstacle, bool (n,).

    points (n, L + 1, 2) the arm's polyline; low, high (M, 2) the obstacles' corners. Link
    a + μ b (μ ∈ [0, 1], b = next point − a) meets the vertical edge x = e, y = y_lo + λ h
    (λ ∈ [0, 1]) if μ = (e − a_x)/(b_x + ε) and λ = (a_y − y_lo + μ b_y)/(h + ε) both lie in
    [0, 1], and the horizontal edges likewise (ε = 1e-15, the authors' test). Only the (link,
    obstacle) pairs whose bounding boxes overlap within ``slack`` are tested: no other pair can
    pass.
    """
    start, end = points[:, :-1], points[:, 1:]
    box_lo, box_hi = np.minimum(start, end), np.maximum(start, end)  # (n, L, 2)
    row, link = np.nonzero(  # the links near any obstacle, then the obstacles near each
        np.all((box_lo <= high.max(axis=0) + slack) & (box_hi >= low.min(axis=0) - slack), axis=2)
    )
    near = (box_lo[row, link, None] <= high + slack) & (box_hi[row, link, None] >= low - slack)
    pair, k = np.nonzero(np.all(near, axis=2))  # (p,) indices into (row, link) and the obstacles
    row, link = row[pair], link[pair]
    a, b = start[row, link], end[row, link] - start[row, link]  # (p, 2)
    lo, hi = low[k], high[k]
    width, height = hi[:, 0] - lo[:, 0], hi[:, 1] - lo[:, 1]
    hit = np.zeros(row.shape[0], dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for x_edge in (lo[:, 0], hi[:, 0]):  # vertical edges, from (x_edge, y_lo) up by height
            mu = (x_edge - a[:, 0]) / (b[:, 0] + _EPS)
            lam = (a[:, 1] - lo[:, 1] + mu * b[:, 1]) / (height + _EPS)
            hit |= (mu >= 0) & (mu <= 1) & (lam >= 0) & (lam <= 1)
        for y_edge in (lo[:, 1], hi[:, 1]):  # horizontal edges, from (x_lo, y_edge) right by width
            mu = (y_edge - a[:, 1]) / (b[:, 1] + _EPS)
            lam = (a[:, 0] - lo[:, 0] + mu * b[:, 0]) / (width + _EPS)
            hit |= (mu >= 0) & (mu <= 1) & (lam >= 0) & (lam <= 1)
    collision = np.zeros(points.shape[0], dtype=bool)
    collision[row[hit]] = True
    return collision


def _succeeded(details: dict[str, np.ndarray]) -> np.ndarray:
    return (details["distance"] < SUCCESS_DISTANCE) & ~details["collision"]


class PlanarObstacle:
    """SVSL's planar reacher with obstacles (see the module docstring), evaluated for whole batches.

    Parameters
    ----------
    n_links : int
        Links of the arm (10); θ has one relative joint angle per link.
    link_length : float
        Length of every link (1).
    obstacles : array, shape (M, 2, 2)
        Axis-aligned rectangles, each ((x_min, y_min), (x_max, y_max)) with min < max.
    context_bounds : array, shape (2, 2)
        The box of targets, ((x_min, y_min), (x_max, y_max)): the test distribution and the
        contexts accepted without penalty.
    distance_weight : float
        Weight of ‖ee − c‖² (2).
    regularizer_weight : float
        Weight of ‖wrap(θ_{2:})‖² (1).
    collision_penalty : float
        Paid if a link crosses an obstacle edge (3).
    outside_penalty : float
        Paid if the target lies outside the box (10).

    Attributes
    ----------
    component_start : ComponentStart
        Where the authors start SVSL's components: expert mean 0 (no context dependence),
        covariance diag(5, 0.19, …, 0.19); context mean ~ N(box centre, diag(1.5², 3²)), context
        covariance I (``Planar_Reacher_2d_Run.py``).

    Examples
    --------
    >>> import numpy as np
    >>> task = PlanarObstacle()
    >>> contexts = task.sample_contexts(3, np.random.default_rng(0))
    >>> rewards, details = task.evaluate_details(contexts, np.zeros((3, 10)))
    >>> rewards.shape, sorted(details)
    ((3,), ['collision', 'distance', 'end_effector', 'outside'])
    """

    dim_context = 2

    def __init__(
        self,
        *,
        n_links: int = 10,
        link_length: float = 1.0,
        obstacles: Sequence[Sequence[Sequence[float]]] | np.ndarray = OBSTACLES,
        context_bounds: Sequence[Sequence[float]] | np.ndarray = CONTEXT_BOUNDS,
        distance_weight: float = 2.0,
        regularizer_weight: float = 1.0,
        collision_penalty: float = 3.0,
        outside_penalty: float = 10.0,
    ) -> None:
        self.dim_theta = check_count(n_links, "n_links")
        self.link_length = check_positive(link_length, "link_length")
        self.obstacles = check_array(obstacles, "obstacles", (None, 2, 2))
        if np.any(self.obstacles[:, 0] >= self.obstacles[:, 1]):
            raise ValueError("obstacles must be ((x_min, y_min), (x_max, y_max)) with min < max")
        reach = self.link_length * self.dim_theta
        self._slack = _MARGIN * (1.0 + reach + float(np.abs(self.obstacles).max(initial=0.0)))
        self.context_bounds = check_array(context_bounds, "context_bounds", (2, self.dim_context))
        if np.any(self.context_bounds[0] > self.context_bounds[1]):
            raise ValueError("context_bounds must be (low, high) with low ≤ high")
        self.distance_weight = check_positive(distance_weight, "distance_weight", allow_zero=True)
        self.regularizer_weight = check_positive(
            regularizer_weight, "regularizer_weight", allow_zero=True
        )
        self.collision_penalty = check_positive(
            collision_penalty, "collision_penalty", allow_zero=True
        )
        self.outside_penalty = check_positive(outside_penalty, "outside_penalty", allow_zero=True)
        expert_cov = np.eye(self.dim_theta) * (1 / 2 * 3.8) * 0.1  # the authors' 0.19, bit for bit
        expert_cov[0, 0] = 5.0
        self.component_start = ComponentStart(
            expert_A=np.zeros((self.dim_theta, self.dim_context + 1)),
            expert_cov=expert_cov,
            context_mean_loc=np.mean(self.context_bounds, axis=0),
            context_mean_std=np.array([1.5, 3.0]),
            context_cov=np.eye(self.dim_context),
            context_bounds=self.context_bounds,
        )

    def __repr__(self) -> str:
        return f"PlanarObstacle(n_links={self.dim_theta}, obstacles={self.obstacles.shape[0]})"

    # ------------------------------------------------------------------ task interface

    def sample_contexts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Targets uniform in the box (the test distribution), shape (n, 2)."""
        if isinstance(n, bool | np.bool_) or int(n) != n or n < 0:
            raise ValueError(f"n must be an integer ≥ 0, got {n!r}")
        low, high = self.context_bounds
        return check_rng(rng).uniform(low, high, size=(int(n), self.dim_context))

    def _check(self, contexts: np.ndarray, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        contexts = check_array(contexts, "contexts", (None, self.dim_context))
        thetas = check_array(thetas, "thetas", (contexts.shape[0], self.dim_theta))
        return contexts, thetas

    def _links(self, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The links' vectors (n, L) in x and in y."""
        angles = np.cumsum(thetas, axis=1)
        return self.link_length * np.cos(angles), self.link_length * np.sin(angles)

    def joint_positions(self, thetas: np.ndarray) -> np.ndarray:
        """The base, the joints and the end effector, shape (n, L + 1, 2)."""
        thetas = check_array(thetas, "thetas", (None, self.dim_theta))
        link_x, link_y = self._links(thetas)
        return self._points(link_x, link_y)

    @staticmethod
    def _points(link_x: np.ndarray, link_y: np.ndarray) -> np.ndarray:
        zeros = np.zeros((link_x.shape[0], 1))
        return np.stack(
            [
                np.concatenate([zeros, np.cumsum(link_x, axis=1)], axis=1),
                np.concatenate([zeros, np.cumsum(link_y, axis=1)], axis=1),
            ],
            axis=2,
        )

    def outside(self, contexts: np.ndarray) -> np.ndarray:
        """bool (n,): a coordinate of the target lies outside the box (the bounds are inside)."""
        contexts = check_array(contexts, "contexts", (None, self.dim_context))
        return outside_bounds(contexts, self.context_bounds)

    def evaluate_details(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Rewards and what they are made of.

        Parameters
        ----------
        contexts : array, shape (n, 2)
            Targets.
        thetas : array, shape (n, L)
            Relative joint angles.
        components : ignored

        Returns
        -------
        rewards : array, shape (n,)
        details : dict
            ``distance`` (n,) ‖ee − c‖; ``collision`` (n,) bool, a link crosses an obstacle edge;
            ``outside`` (n,) bool, the target lies outside the box; ``end_effector`` (n, 2).
        """
        contexts, thetas = self._check(contexts, thetas)
        link_x, link_y = self._links(thetas)
        end_effector = np.stack([np.sum(link_x, axis=1), np.sum(link_y, axis=1)], axis=1)
        points = self._points(link_x, link_y)
        collision = _crosses(points, self.obstacles[:, 0], self.obstacles[:, 1], self._slack)
        distance = np.linalg.norm(contexts - end_effector, axis=1)
        outside = self.outside(contexts)
        regularizer = np.linalg.norm(wrap_angle(thetas)[:, 1:], axis=1) ** 2
        # the authors' order: (distance + regulariser + outside) + collision
        rewards = -self.distance_weight * distance**2 - self.regularizer_weight * regularizer
        rewards = np.where(outside, rewards - self.outside_penalty, rewards)
        rewards = np.where(collision, rewards - self.collision_penalty, rewards)
        details = {
            "distance": distance,
            "collision": collision,
            "outside": outside,
            "end_effector": end_effector,
        }
        return rewards, details

    def evaluate(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray | None = None
    ) -> np.ndarray:
        """Rewards, shape (n,), for targets (n, 2) and joint angles (n, L)."""
        return self.evaluate_details(contexts, thetas)[0]

    def success(self, contexts: np.ndarray, thetas: np.ndarray) -> np.ndarray:
        """bool (n,): the end effector within :data:`SUCCESS_DISTANCE` of the target, no collision."""
        _, details = self.evaluate_details(contexts, thetas)
        return _succeeded(details)

    def test_performance(
        self,
        policy: GaussianMixturePolicy | LocalExpertsPolicy,
        rng: np.random.Generator,
        n: int = 1000,
    ) -> dict[str, float]:
        """A policy as it plays: ``n`` targets from the test distribution, a component from the
        policy's gating for each, θ from that component.

        Returns
        -------
        dict
            ``reward``: the mean reward; ``success``: the fraction of successes (:meth:`success`);
            ``collision``: the fraction of collisions.
        """
        rng = check_rng(rng)
        contexts = self.sample_contexts(check_count(n, "n"), rng)
        thetas, _ = policy.sample(contexts, rng)
        rewards, details = self.evaluate_details(contexts, thetas)
        return {
            "reward": float(rewards.mean()),
            "success": float(_succeeded(details).mean()),
            "collision": float(details["collision"].mean()),
        }

    def summary_metrics(self, arrays: Mapping[str, np.ndarray]) -> dict[str, SummaryMetric]:
        """The results table's columns of a finished trial (:class:`~ladips.tasks.protocol.ReportsSummary`):
        the success rate and the mean reward of the last :meth:`test_performance` (the runner's
        ``test_success`` and ``test_reward``; NaN if the trial has none) and the number of
        components at the end (the length of ``final_active``)."""

        def last(key: str) -> float:
            values = np.asarray(arrays.get(key, [np.nan]), dtype=float)
            finite = values[np.isfinite(values)]
            return float(finite[-1]) if finite.size else float("nan")

        return {
            "success": SummaryMetric("success rate [%]", 100 * last("test_success"), ".1f"),
            "test_reward": SummaryMetric("test reward", last("test_reward"), ".3f"),
            "components": SummaryMetric(
                "final K", float(np.size(arrays.get("final_active", []))), ".0f"
            ),
        }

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
        """The obstacles, the target box, each component's region and arm postures
        (:class:`~ladips.tasks.protocol.DrawsFigures`): see
        :func:`ladips.tasks.obstacle_draw.draw_figures`."""
        return _draw.draw_figures(
            self, policy, out, check_rng(rng), prefix=prefix, animate=animate, title=title
        )

    # ------------------------------------------------------------------ initial policies

    def initial_local_experts(self, K: int, rng: np.random.Generator) -> LocalExpertsPolicy:
        """SVSL's start: K components from :attr:`component_start` (the authors start with K = 1)."""
        return self.component_start.draw(K, rng)

    def initial_policy(self, K: int, rng: np.random.Generator) -> GaussianMixturePolicy:
        """The same start as a softmax-gated mixture (:meth:`LocalExpertsPolicy.as_mixture`): K
        experts with the authors' start, told apart by the Bayes gating of their random context
        distributions (identical experts under a uniform gating would never separate)."""
        return self.initial_local_experts(K, rng).as_mixture()
