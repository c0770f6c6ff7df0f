"""Tasks: batched ``sample_contexts`` / ``evaluate`` objects (SPEC §4) and test functions."""

from .reaching import PlanarReaching
from .toy import ContextualQuadratic, FourOptima

__all__ = ["ContextualQuadratic", "FourOptima", "PlanarReaching"]
