"""The learners: LaDiPS (and contextual MORE, its K = 1 case) and the HiREPS / C-REPS baselines."""

from .base import Batch, Learner, Task, optimize
from .hireps import CREPS, HiREPS
from .ladips import ContextualMORE, LaDiPS

__all__ = ["CREPS", "Batch", "ContextualMORE", "HiREPS", "LaDiPS", "Learner", "Task", "optimize"]
