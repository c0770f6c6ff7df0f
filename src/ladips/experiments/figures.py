"""The figures a run folder holds: their names, formats and axis labels (drawn by
:mod:`ladips.experiments.plots`; the runner deletes them when a run is restarted)."""

from __future__ import annotations

import os
from pathlib import Path

from ..policy import ACTIVE_THRESHOLD

__all__ = ["CURVES", "FIGURES", "FORMATS", "figure_paths"]

CURVES = {
    "best_reward": ("best sub-policy reward", "reward"),
    "diversity": ("diversity distance", "linear"),
    "mean_reward": ("mean reward of the learning rollouts", "reward"),
    "policy_reward": ("average reward of the policy (evaluation rollouts)", "reward"),
    "active": (f"active sub-policies (mean gating ≥ {ACTIVE_THRESHOLD:g})", "linear"),
    "test_reward": ("test reward (the policy as it plays, test contexts)", "reward"),
    "test_success": ("success rate (the policy as it plays, test contexts)", "linear"),
    "tell_K": ("components K", "linear"),
}
"""Curve key -> (axis label, scale) of :func:`~ladips.experiments.plots.plot_runs`; scale ``reward`` is the task's reward axis
(``RunResults.presentation["reward_axis"]``)."""

FIGURES = ("trajectories", *CURVES)
"""The stems of the figures :func:`~ladips.experiments.plots.plot_runs` may write."""

FORMATS = ("png", "svg")
"""The formats every figure is saved in."""


def figure_paths(out: str | os.PathLike) -> list[Path]:
    """Every file :func:`~ladips.experiments.plots.plot_runs` may write into folder ``out`` (whether it exists or not)."""
    return [Path(out) / f"{stem}.{fmt}" for stem in FIGURES for fmt in FORMATS]
