"""What the evaluation, the pictures and the MuJoCo scene read of a table tennis task.

:class:`TableTennisModel` is the structural type of :class:`~ladips.tasks.table_tennis.task.TableTennis`
as its helper modules see it (:mod:`.evaluation`, :mod:`.draw`, :mod:`.mujoco_scene`): the task
imports them, they import this protocol, so imports run one way.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from .physics import BallPhysics
from .robot import Robot
from .strokes import Stroke

__all__ = ["TableTennisModel"]


class TableTennisModel(Protocol):
    """The attributes and methods of :class:`~ladips.tasks.table_tennis.task.TableTennis` that its
    helpers use (see that class for their meaning)."""

    ball: BallPhysics
    robot: Robot
    strokes: tuple[Stroke, ...]
    restitution: float
    dt: float
    n_steps: int
    times: np.ndarray
    launch_position: np.ndarray
    racket_start: np.ndarray
    arrival_time: float
    arrival_range: np.ndarray
    return_time: float
    targets: np.ndarray
    joint_penalty: float
    max_flight_time: float
    initial_std: np.ndarray
    reach_radius: float
    reach_share: float

    def evaluate(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray | None = None
    ) -> np.ndarray: ...

    def evaluate_details(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None = None,
        *,
        paths: bool = False,
    ) -> tuple[np.ndarray, dict[str, Any]]: ...

    def sample_contexts(self, n: int, rng: np.random.Generator) -> np.ndarray: ...

    def arrival_points(self, n: int, rng: np.random.Generator) -> np.ndarray: ...

    def launch_velocities(self, arrival: np.ndarray) -> np.ndarray: ...

    def ball_velocities(self, contexts: np.ndarray) -> np.ndarray: ...

    def contexts_at(self, arrival: np.ndarray) -> np.ndarray: ...

    def stroke_of(self, components: np.ndarray) -> np.ndarray: ...

    def joint_trajectories(
        self, thetas: np.ndarray, components: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...
