"""The table tennis task (paper IV-C): ball physics, a 9-DoF robot, imitated strokes, the launcher.

See :class:`~ladips.tasks.table_tennis.task.TableTennis` and docs/table_tennis.md.
"""

from .arrival import ArrivalTableTennis
from .config import Scoring, Serve, StrokeDesign
from .outcome import OUTCOMES, TARGETS
from .physics import BallPhysics
from .robot import Robot
from .task import TableTennis

__all__ = [
    "OUTCOMES",
    "TARGETS",
    "ArrivalTableTennis",
    "BallPhysics",
    "Robot",
    "Scoring",
    "Serve",
    "StrokeDesign",
    "TableTennis",
]
