"""Gymnasium environment of the planar reaching task, in the episodic convention (SPEC §4).

Observation = the context (the base joint's start angle), action = θ (the 15 DMP weights), one step =
one whole rollout, after which the episode terminates. The environment wraps a
:class:`~ladips.tasks.reaching.PlanarReaching` object: rewards and details come from its ``evaluate``.

Importing this module registers ``"ladips/PlanarReaching-v0"``::

    import gymnasium
    import ladips.tasks.gym_env  # noqa: F401  (registers the environment)

    env = gymnasium.make("ladips/PlanarReaching-v0", tracking="ideal")

or, without the import, ``gymnasium.make("ladips.tasks.gym_env:ladips/PlanarReaching-v0")``.
Gymnasium is an optional dependency (``pip install ladips[gym]``); ``import ladips`` does not need it.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from .reaching import PlanarReaching

__all__ = ["ENV_ID", "PlanarReachingEnv"]

ENV_ID = "ladips/PlanarReaching-v0"


class PlanarReachingEnv(gymnasium.Env):
    """One episode = one reaching rollout: ``reset`` draws a context, ``step(θ)`` runs the arm.

    Parameters
    ----------
    task : PlanarReaching, optional
        The task to wrap; default ``PlanarReaching(**task_kwargs)``.
    action_bound : float
        The action space is the box [−action_bound, action_bound]^dθ (the initial policy draws θ with
        standard deviation ≈ 1.4). Any finite action is evaluated; none is clipped.
    render_mode : None
        No rendering (use :meth:`PlanarArm.to_mjcf` with MuJoCo for pictures).
    **task_kwargs
        Passed to :class:`PlanarReaching` when ``task`` is not given.

    Notes
    -----
    ``info`` of a step holds ``end_effector_via`` (2,) and ``end_effector_final`` (2,), the end effector
    at the via step and the last step, ``end_effector`` (T, 2), the whole path, and ``diverged``.
    ``reset(options={"context": x})`` sets the context instead of drawing it.
    """

    metadata = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(
        self,
        task: PlanarReaching | None = None,
        *,
        action_bound: float = 10.0,
        render_mode: str | None = None,
        **task_kwargs: Any,
    ) -> None:
        if task is not None and task_kwargs:
            raise ValueError("task_kwargs must be empty when a task is given")
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")
        self.task = PlanarReaching(**task_kwargs) if task is None else task
        if not isinstance(self.task, PlanarReaching):
            raise ValueError(f"task must be a PlanarReaching, got {type(self.task).__name__}")
        action_bound = float(action_bound)
        if not (np.isfinite(action_bound) and action_bound > 0):
            raise ValueError(f"action_bound must be finite and > 0, got {action_bound!r}")
        self.render_mode = render_mode
        low, high = self.task.context_range
        self.observation_space = spaces.Box(low, high, shape=(1,), dtype=np.float64)
        self.action_space = spaces.Box(
            -action_bound, action_bound, shape=(self.task.dim_theta,), dtype=np.float64
        )
        self._context: np.ndarray | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw a context x ~ p(x) from ``self.np_random`` (or take ``options["context"]``)."""
        super().reset(seed=seed)
        if options and "context" in options:
            context = np.asarray(options["context"], dtype=np.float64).reshape(-1)
            if context.shape != (1,) or not np.all(np.isfinite(context)):
                raise ValueError(f"options['context'] must be one finite number, got {context}")
        else:
            context = self.task.sample_contexts(1, self.np_random)[0]
        self._context = context
        return context.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Run one rollout with θ = ``action``; the episode then terminates."""
        if self._context is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.task.dim_theta,):
            raise ValueError(f"action must have shape ({self.task.dim_theta},), got {action.shape}")
        rewards, details = self.task.evaluate(
            self._context[None], action[None], return_details=True
        )
        path = details["end_effector"][0]
        info = {
            "end_effector_via": path[self.task.via_step].copy(),
            "end_effector_final": path[-1].copy(),
            "end_effector": path.copy(),
            "diverged": bool(details["diverged"][0]),
        }
        return self._context.copy(), float(rewards[0]), True, False, info


def register() -> None:
    """Register ``"ladips/PlanarReaching-v0"`` with gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=f"{__name__}:PlanarReachingEnv")


register()
