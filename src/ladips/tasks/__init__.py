"""Tasks: batched ``sample_contexts`` / ``evaluate`` objects (docs/tasks.md) and test functions."""

from .obstacle import PlanarObstacle
from .protocol import (
    REWARD_AXES,
    DeclaresRewardAxis,
    DrawsFigures,
    DrawsScene,
    EvaluatesSubpolicies,
    Renders,
    ReportsSummary,
    Scene,
    SummaryMetric,
    Task,
)
from .reaching import PlanarReaching
from .table_tennis import ArrivalTableTennis, TableTennis
from .toy import ContextualQuadratic, FourOptima

__all__ = [
    "REWARD_AXES",
    "ArrivalTableTennis",
    "ContextualQuadratic",
    "DeclaresRewardAxis",
    "DrawsFigures",
    "DrawsScene",
    "EvaluatesSubpolicies",
    "FourOptima",
    "PlanarObstacle",
    "PlanarReaching",
    "Renders",
    "ReportsSummary",
    "Scene",
    "SummaryMetric",
    "TableTennis",
    "Task",
]


def __getattr__(name: str) -> object:
    """``ladips.tasks.GymnasiumTask`` is imported on first use, so that ``import ladips`` does not
    import the optional gymnasium (``pip install ladips[gym]``)."""
    if name == "GymnasiumTask":
        from .gym_adapter import GymnasiumTask

        return GymnasiumTask
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
