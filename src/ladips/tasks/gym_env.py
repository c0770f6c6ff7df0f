"""Gymnasium environments of the tasks, in the episodic convention.

Observation = the context, action = θ, one step = one whole rollout, after which the episode
terminates; ``step`` after that raises ``gymnasium.error.ResetNeeded`` until ``reset`` is called. Each
environment wraps a task object: rewards and details come from its ``evaluate``.

- ``"ladips/PlanarReaching-v0"`` (:class:`PlanarReachingEnv`): observation = the base joint's start
  angle, action = the 15 DMP weights.
- ``"ladips/TableTennis-v0"`` (:class:`TableTennisEnv`): observation = the ball's initial velocity
  (3,), action = the 9 DMP goals of the stroke. The stroke (``"forehand"`` or ``"backhand"``) is an
  argument of the environment and can be changed per episode with
  ``reset(options={"stroke": "backhand"})``; ``info["stroke"]`` says which one was played.
- ``"ladips/TableTennisArrival-v0"`` (:class:`TableTennisArrivalEnv`): the same with the ball's
  arrival offset u ∈ [−1, 1] as the observation (:class:`~ladips.tasks.table_tennis.ArrivalTableTennis`).
- ``"ladips/PlanarObstacle-v0"`` (:class:`PlanarObstacleEnv`): observation = the target (x, y) in
  the task's box, action = the 10 relative joint angles of SVSL's obstacle reacher.

``reset(options={"context": x})`` sets the context instead of drawing it; it must have the task's
context shape, be finite and lie in the observation space (the task's context range).

Importing this module registers the four ids::

    import gymnasium
    import ladips.tasks.gym_env  # noqa: F401  (registers the environments)

    env = gymnasium.make("ladips/PlanarReaching-v0", tracking="ideal")

or, without the import, ``gymnasium.make("ladips.tasks.gym_env:ladips/PlanarReaching-v0")``.
Gymnasium is an optional dependency (``pip install ladips[gym]``); ``import ladips`` does not need it.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from .obstacle import PlanarObstacle
from .reaching import PlanarReaching
from .table_tennis import ArrivalTableTennis, TableTennis
from .table_tennis.strokes import STROKE_NAMES

__all__ = [
    "ENV_ID",
    "OBSTACLE_ENV_ID",
    "TABLE_TENNIS_ARRIVAL_ENV_ID",
    "TABLE_TENNIS_ENV_ID",
    "EpisodicTaskEnv",
    "PlanarObstacleEnv",
    "PlanarReachingEnv",
    "TableTennisArrivalEnv",
    "TableTennisEnv",
]

ENV_ID = "ladips/PlanarReaching-v0"
TABLE_TENNIS_ENV_ID = "ladips/TableTennis-v0"
TABLE_TENNIS_ARRIVAL_ENV_ID = "ladips/TableTennisArrival-v0"
OBSTACLE_ENV_ID = "ladips/PlanarObstacle-v0"


class EpisodicTaskEnv(gymnasium.Env):
    """Shared logic of the episodic task environments: one episode = one rollout of a task.

    Subclasses set :attr:`task_class` and the spaces and implement :meth:`_rollout`; a subclass
    with ``"rgb_array"`` in ``metadata["render_modes"]`` implements :meth:`_render_frame`, which
    :meth:`render` calls (Gymnasium's convention: None without a render mode).

    Parameters
    ----------
    task : object, optional
        The task to wrap (an instance of :attr:`task_class`); default ``task_class(**task_kwargs)``.
    render_mode : None or str
        One of ``metadata["render_modes"]`` (none for the base class).
    render_size : tuple of int
        (width, height) of the frames of :meth:`render`.
    **task_kwargs
        Passed to :attr:`task_class` when ``task`` is not given.
    """

    metadata = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention
    task_class: type = object
    observation_space: spaces.Box  # the context, shape (dx,)
    action_space: spaces.Box  # θ, shape (dθ,)

    def __init__(
        self,
        task: Any = None,
        *,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 360),
        **task_kwargs: Any,
    ) -> None:
        if task is not None and task_kwargs:
            raise ValueError("task_kwargs must be empty when a task is given")
        modes = self.metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}")
        self.task = self.task_class(**task_kwargs) if task is None else task
        if not isinstance(self.task, self.task_class):
            raise ValueError(
                f"task must be a {self.task_class.__name__}, got {type(self.task).__name__}"
            )
        self.render_mode = render_mode
        width, height = (int(v) for v in render_size)
        if width < 1 or height < 1:
            raise ValueError(f"render_size must be positive, got {render_size!r}")
        self.render_size = (width, height)
        self._context: np.ndarray | None = None
        self._done = False

    def _check_context(self, value: Any) -> np.ndarray:
        space = self.observation_space
        try:
            context = np.asarray(value, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise ValueError(f"options['context'] must be numeric, got {value!r}") from None
        if context.shape != space.shape:
            raise ValueError(
                f"options['context'] must have {space.shape[0]} entries, got shape {context.shape}"
            )
        if not np.all(np.isfinite(context)):
            raise ValueError(f"options['context'] must be finite, got {context}")
        if not space.contains(context):
            raise ValueError(
                f"options['context'] must lie in the task's context range "
                f"[{space.low}, {space.high}], got {context}"
            )
        return context

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw a context x ~ p(x) from ``self.np_random`` (or take ``options["context"]``)."""
        super().reset(seed=seed)
        options = dict(options or {})
        self._reset_options(options)
        if "context" in options:
            context = self._check_context(options["context"])
        else:
            context = self.task.sample_contexts(1, self.np_random)[0]
        self._context = context
        self._done = False
        return context.copy(), {}

    def _reset_options(self, options: dict[str, Any]) -> None:
        """Subclass hook for options other than ``context``."""

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Run one rollout with θ = ``action``; the episode then terminates."""
        if self._context is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        if self._done:
            raise gymnasium.error.ResetNeeded(
                "the episode has terminated (one step = one rollout): call reset() before step()"
            )
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape}, got {action.shape}"
            )
        if not np.all(np.isfinite(action)):
            raise ValueError("action must be finite")
        reward, info = self._rollout(self._context, action)
        self._done = True
        return self._context.copy(), float(reward), True, False, info

    def _rollout(self, context: np.ndarray, action: np.ndarray) -> tuple[float, dict[str, Any]]:
        raise NotImplementedError

    def render(self) -> np.ndarray | None:
        """An (H, W, 3) uint8 frame (``render_mode="rgb_array"``): the last rollout, or the start
        after a reset (see the subclass); None without a render mode."""
        if self.render_mode != "rgb_array":
            return None
        if self._context is None:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        width, height = self.render_size
        return self._render_frame(width, height)

    def _render_frame(self, width: int, height: int) -> np.ndarray:
        raise NotImplementedError


class PlanarReachingEnv(EpisodicTaskEnv):
    """One episode = one reaching rollout: ``reset`` draws a context, ``step(θ)`` runs the arm.

    Parameters
    ----------
    task : PlanarReaching, optional
        The task to wrap; default ``PlanarReaching(**task_kwargs)``.
    action_bound : float
        The action space is the box [−action_bound, action_bound]^dθ (the initial policy draws θ with
        standard deviation ≈ 1.4). Any finite action is evaluated; none is clipped.
    render_mode : None or "rgb_array"
        ``"rgb_array"``: :meth:`render` returns an (H, W, 3) uint8 MuJoCo frame of the arm (needs
        ``ladips[mujoco]`` and an offscreen GL backend, docs/tasks.md §3.1).
    render_step : int, optional
        The control step :meth:`render` shows of the last rollout (default: its last step); before
        the first step after a reset, the start pose of the context.
    render_size : tuple of int
        (width, height) of the frames.
    **task_kwargs
        Passed to :class:`PlanarReaching` when ``task`` is not given.

    Notes
    -----
    ``info`` of a step holds ``end_effector_via`` (2,) and ``end_effector_final`` (2,), the end effector
    at the via step and the last step, ``end_effector`` (T, 2), the whole path, and ``diverged``.
    """

    task_class = PlanarReaching
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}  # noqa: RUF012

    def __init__(
        self,
        task: PlanarReaching | None = None,
        *,
        action_bound: float = 10.0,
        render_mode: str | None = None,
        render_step: int | None = None,
        render_size: tuple[int, int] = (480, 360),
        **task_kwargs: Any,
    ) -> None:
        super().__init__(task, render_mode=render_mode, render_size=render_size, **task_kwargs)
        steps = self.task.n_steps
        if render_step is not None and (
            int(render_step) != render_step or not 0 <= render_step <= steps
        ):
            raise ValueError(
                f"render_step must be None or an integer in [0, {steps}], got {render_step!r}"
            )
        self.render_step = None if render_step is None else int(render_step)
        self._last_q: np.ndarray | None = None  # (T, 3) joint angles of the last rollout
        action_bound = float(action_bound)
        if not (np.isfinite(action_bound) and action_bound > 0):
            raise ValueError(f"action_bound must be finite and > 0, got {action_bound!r}")
        low, high = self.task.context_range
        self.observation_space = spaces.Box(low, high, shape=(1,), dtype=np.float64)
        self.action_space = spaces.Box(
            -action_bound, action_bound, shape=(self.task.dim_theta,), dtype=np.float64
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """As :meth:`EpisodicTaskEnv.reset`; :meth:`render` then shows the start pose."""
        observation, info = super().reset(seed=seed, options=options)
        self._last_q = self.task.start_angles(observation[None])
        return observation, info

    def _render_frame(self, width: int, height: int) -> np.ndarray:
        """The arm: after a step the last rollout at ``render_step`` (default its last control
        step); after a reset the start pose."""
        q = self._last_q
        if q is None:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        step = len(q) - 1 if self.render_step is None or len(q) == 1 else self.render_step
        return self.task.render_frames(q[step][None], width=width, height=height)[0]

    def _rollout(self, context: np.ndarray, action: np.ndarray) -> tuple[float, dict[str, Any]]:
        rewards, details = self.task.evaluate_details(context[None], action[None])
        self._last_q = details["joint_positions"][0]
        path = details["end_effector"][0]
        info = {
            "end_effector_via": path[self.task.via_step].copy(),
            "end_effector_final": path[-1].copy(),
            "end_effector": path.copy(),
            "diverged": bool(details["diverged"][0]),
        }
        return float(rewards[0]), info


class TableTennisEnv(EpisodicTaskEnv):
    """One episode = one table tennis stroke: ``reset`` launches a ball, ``step(θ)`` plays the stroke.

    Parameters
    ----------
    task : TableTennis, optional
        The task to wrap; default ``TableTennis(**task_kwargs)``.
    stroke : {"forehand", "backhand"}
        The stroke whose goals the action sets; ``reset(options={"stroke": ...})`` changes it from
        that episode on.
    action_margin : float
        The action space is the joint-limit box widened by ``action_margin`` on every side (m for the
        base, rad for the arm). Any finite action is evaluated; none is clipped (leaving the limits is
        penalised by the task).
    render_mode : None or "rgb_array"
        ``"rgb_array"``: :meth:`render` returns an (H, W, 3) uint8 MuJoCo frame of the scene
        (:func:`ladips.tasks.table_tennis.draw.render_frames`; needs ``ladips[mujoco]`` and an
        offscreen GL backend): after a step the robot and racket at the hit (at the ball's
        arrival time for a miss) with the ball's path, after a reset the stroke's start pose and
        the ball at its launch point.
    render_size : tuple of int
        (width, height) of the frames.
    **task_kwargs
        Passed to :class:`TableTennis` when ``task`` is not given.

    Notes
    -----
    ``info`` of a step: ``stroke`` (str), ``hit`` (bool), ``landed`` (bool: on the opponent's half),
    ``landing`` (2,) (``None`` if the ball did not land on the table: NaN
    would make two equal infos compare unequal), ``nearest_target`` (int, −1 if not
    landed), ``outcome`` (str, one of :data:`ladips.tasks.table_tennis.OUTCOMES`) and
    ``joint_violation`` (float).
    """

    task_class = TableTennis
    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}  # noqa: RUF012

    def __init__(
        self,
        task: TableTennis | None = None,
        *,
        stroke: str = "forehand",
        action_margin: float = 1.0,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 360),
        **task_kwargs: Any,
    ) -> None:
        super().__init__(task, render_mode=render_mode, render_size=render_size, **task_kwargs)
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # the last stroke
        self.stroke = self._check_stroke(stroke, "stroke")
        action_margin = float(action_margin)
        if not (np.isfinite(action_margin) and action_margin >= 0):
            raise ValueError(f"action_margin must be finite and ≥ 0, got {action_margin!r}")
        robot = self.task.robot
        self.observation_space = spaces.Box(
            np.array(self.task.context_low), np.array(self.task.context_high), dtype=np.float64
        )
        self.action_space = spaces.Box(
            robot.lower - action_margin, robot.upper + action_margin, dtype=np.float64
        )

    @staticmethod
    def _check_stroke(stroke: Any, name: str) -> str:
        if stroke not in STROKE_NAMES:
            raise ValueError(f"{name} must be one of {STROKE_NAMES}, got {stroke!r}")
        return str(stroke)

    def _reset_options(self, options: dict[str, Any]) -> None:
        self._last = None
        if "stroke" in options:
            self.stroke = self._check_stroke(options["stroke"], "options['stroke']")

    def _render_frame(self, width: int, height: int) -> np.ndarray:
        """The last stroke at the hit with the ball's path, or the start after a reset."""
        from .table_tennis.draw import (
            render_frames,
            render_stroke,
            rollouts,
            shown_time,
            stroke_caption,
        )

        task = self.task
        if self._last is None:
            component = np.array([STROKE_NAMES.index(self.stroke)])
            q0 = task.joint_trajectories(np.zeros((1, 9)), component)[0][0, 0]  # start pose
            label = f"{self.stroke}: start"
            return render_frames(
                task,
                q0[None],
                task.launch_position[None],
                width=width,
                height=height,
                labels=[label],
            )[0]
        context, action, component = self._last
        _, details = task.evaluate_details(context[None], action[None], component)
        caption = f"{self.stroke}: {stroke_caption(task, details, 0)}"
        stroke = rollouts(task, context[None], action[None], component, [caption])[0]
        return render_stroke(
            task, stroke, shown_time(task, stroke), caption, width=width, height=height
        )

    def _rollout(self, context: np.ndarray, action: np.ndarray) -> tuple[float, dict[str, Any]]:
        from .table_tennis import OUTCOMES

        component = np.array([STROKE_NAMES.index(self.stroke)])
        self._last = (context.copy(), action.copy(), component)
        rewards, d = self.task.evaluate_details(context[None], action[None], component)
        info = {
            "stroke": self.stroke,
            "hit": bool(d["hit"][0]),
            "landed": bool(d["landed"][0]),
            "landing": None if np.isnan(d["landing"][0, 0]) else d["landing"][0].copy(),
            "nearest_target": int(d["nearest_target"][0]),
            "outcome": OUTCOMES[int(d["outcome"][0])],
            "joint_violation": float(d["joint_violation"][0]),
        }
        return float(rewards[0]), info


class TableTennisArrivalEnv(TableTennisEnv):
    """:class:`TableTennisEnv` on :class:`~ladips.tasks.table_tennis.ArrivalTableTennis`: the
    observation is the ball's arrival offset u ∈ [−1, 1] (1,) instead of its initial velocity; the
    arguments, actions, ``info`` and frames are :class:`TableTennisEnv`'s (``task_kwargs`` go to
    :class:`~ladips.tasks.table_tennis.ArrivalTableTennis`)."""

    task_class = ArrivalTableTennis


class PlanarObstacleEnv(EpisodicTaskEnv):
    """One episode = one reach of SVSL's obstacle reacher: ``reset`` draws a target in the box,
    ``step(θ)`` sets the arm's joint angles.

    Parameters
    ----------
    task : PlanarObstacle, optional
        The task to wrap; default ``PlanarObstacle(**task_kwargs)``.
    action_bound : float
        The action space is the box [−action_bound, action_bound]^dθ (default π). Any finite
        action is evaluated; none is clipped.
    **task_kwargs
        Passed to :class:`~ladips.tasks.obstacle.PlanarObstacle` when ``task`` is not given.

    Notes
    -----
    The observation space is the task's ``context_bounds`` box. ``info`` of a step holds
    ``end_effector`` (2,), ``distance`` (float), ``collision`` and ``success`` (bool,
    :meth:`~ladips.tasks.obstacle.PlanarObstacle.success`).
    """

    task_class = PlanarObstacle

    def __init__(
        self,
        task: PlanarObstacle | None = None,
        *,
        action_bound: float = float(np.pi),
        **task_kwargs: Any,
    ) -> None:
        super().__init__(task, **task_kwargs)
        action_bound = float(action_bound)
        if not (np.isfinite(action_bound) and action_bound > 0):
            raise ValueError(f"action_bound must be finite and > 0, got {action_bound!r}")
        low, high = self.task.context_bounds
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self.action_space = spaces.Box(
            -action_bound, action_bound, shape=(self.task.dim_theta,), dtype=np.float64
        )

    def _rollout(self, context: np.ndarray, action: np.ndarray) -> tuple[float, dict[str, Any]]:
        rewards, d = self.task.evaluate_details(context[None], action[None])
        info = {
            "end_effector": d["end_effector"][0].copy(),
            "distance": float(d["distance"][0]),
            "collision": bool(d["collision"][0]),
            "success": bool(self.task.success(context[None], action[None])[0]),
        }
        return float(rewards[0]), info


def register() -> None:
    """Register ``"ladips/PlanarReaching-v0"``, ``"ladips/TableTennis-v0"``,
    ``"ladips/TableTennisArrival-v0"`` and ``"ladips/PlanarObstacle-v0"`` (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=f"{__name__}:PlanarReachingEnv")
    if TABLE_TENNIS_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=TABLE_TENNIS_ENV_ID, entry_point=f"{__name__}:TableTennisEnv")
    if TABLE_TENNIS_ARRIVAL_ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=TABLE_TENNIS_ARRIVAL_ENV_ID, entry_point=f"{__name__}:TableTennisArrivalEnv"
        )
    if OBSTACLE_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=OBSTACLE_ENV_ID, entry_point=f"{__name__}:PlanarObstacleEnv")


register()
