"""The learners: LaDiPS (and contextual MORE, its K = 1 case) and the HiREPS / C-REPS baselines, and SVSL
(a local mixture of experts that chooses its training contexts)."""

from .base import (
    CORE_METRICS,
    NONFINITE_CHOICES,
    Batch,
    CurriculumLearner,
    InfeasibleGatingWarning,
    Learner,
    StarvationWarning,
    check_core_metrics,
    check_max_samples,
    chooses_contexts,
    core_metrics,
)
from .creps import CREPS, CREPSParams
from .hireps import HiREPS, HiREPSParams
from .ladips import LaDiPS, LaDiPSParams
from .more import ContextualMORE, ContextualMOREParams
from .params import HyperParameters
from .svsl import SVSL, SVSLParams

__all__ = [
    "CORE_METRICS",
    "CREPS",
    "NONFINITE_CHOICES",
    "SVSL",
    "Batch",
    "CREPSParams",
    "ContextualMORE",
    "ContextualMOREParams",
    "CurriculumLearner",
    "HiREPS",
    "HiREPSParams",
    "HyperParameters",
    "InfeasibleGatingWarning",
    "LaDiPS",
    "LaDiPSParams",
    "Learner",
    "SVSLParams",
    "StarvationWarning",
    "check_core_metrics",
    "check_max_samples",
    "chooses_contexts",
    "core_metrics",
]
