"""The paper's experiments (SPEC §5): configurations, one command to run them, figures and a table.

Reaching (paper Fig. 2): HiREPS (ε = 0.5, κ = 0.98), LaDiPS α = ln 1 and LaDiPS α = ln 9.9 (ξ = 1,
ε = 0.5, h = 2), K = 10, 20 trials × 100 iterations × 500 rollouts. Table tennis: LaDiPS (K = 8, ξ = 0.5,
ε = 0.01, h = 3, α = ln 3, 50 rollouts per iteration, reuse ≤ 1000) against HiREPS, 10 trials.

:func:`reproduce` runs every configuration into ``OUT/<name>/`` (resumable like ``ladips run``) on one
executor, then writes ``OUT/figures/`` and the Markdown table ``OUT/results.md``
(:func:`results_table`): final mean and 95% bootstrap interval of the best-sub-policy reward and of
the diversity distance, the reaching points covered within 0.1 m, and the active sub-policies.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_write_text
from .config import ExperimentConfig
from .plots import plot_runs
from .results import RunResults, load_run, untrained_warning
from .runner import ExperimentOutcome, run_experiments
from .stats import bootstrap_ci

__all__ = [
    "COVER_RADIUS",
    "PAPER",
    "ReproduceResult",
    "paper_configs",
    "reproduce",
    "results_table",
]

COVER_RADIUS = 0.1
"""A reaching point counts as covered if an active sub-policy's mean distance to it is at most this."""

PAPER: dict[str, tuple[tuple[str, dict[str, Any]], ...]] = {
    "reaching": (
        ("hireps", {"algorithm": "hireps", "label": "HiREPS"}),
        ("ladips_ln1", {"algorithm": "ladips", "params": {"alpha": 0.0}, "label": "LaDiPS α=ln 1"}),
        (
            "ladips_ln9.9",
            {"algorithm": "ladips", "params": {"alpha": "ln9.9"}, "label": "LaDiPS α=ln 9.9"},
        ),
    ),
    "table-tennis": (
        ("hireps", {"algorithm": "hireps", "label": "HiREPS"}),
        ("ladips", {"algorithm": "ladips", "label": "LaDiPS α=ln 3"}),
    ),
}
"""Task -> (folder name, configuration fields) of the paper's configurations."""


def paper_configs(task: str = "reaching", **overrides: Any) -> list[tuple[str, ExperimentConfig]]:
    """The paper's configurations of ``task`` with budget fields changed by ``overrides``
    (``trials``, ``iterations``, ``samples``, ``seed``, ``workers``, ``task_options``, …)."""
    if task not in PAPER:
        raise ValueError(f"task must be one of {sorted(PAPER)}, got {task!r}")
    return [
        (name, ExperimentConfig(task=task, **fields, **overrides)) for name, fields in PAPER[task]
    ]


def _covered(arrays: dict[str, np.ndarray]) -> float:
    """Reaching points within :data:`COVER_RADIUS` of an active sub-policy at the last iteration."""
    if "point_distance" not in arrays:
        return math.nan
    dist = arrays["point_distance"][-1][arrays["final_active"]]
    return float(np.sum(np.any(dist <= COVER_RADIUS, axis=0)))


def _cell(values: np.ndarray, rng: np.random.Generator, fmt: str) -> str:
    values = np.asarray(values, dtype=float)
    if not np.isfinite(values).any():
        return "n/a"
    mean, low, high = bootstrap_ci(values, rng)
    return f"{mean:{fmt}} [{low:{fmt}}, {high:{fmt}}]"


def results_table(runs: list[RunResults], *, rng: np.random.Generator | None = None) -> str:
    """Markdown table of the final results of ``runs``: mean [95% bootstrap interval] over trials,
    and for the best sub-policy reward also the median and the range over trials (a few stalled
    trials can dominate a mean of rewards that span orders of magnitude)."""
    rng = np.random.default_rng(0) if rng is None else rng
    n_points = next(
        (r.arrays[0]["point_distance"].shape[-1] for r in runs if r.has("point_distance")), None
    )
    points = f"points covered ≤ {COVER_RADIUS} m" + (f" (of {n_points})" if n_points else "")
    lines = [
        f"| configuration | trials | best sub-policy reward | median [worst, best trial] "
        f"| diversity distance | {points} | active sub-policies |",
        "|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        best = run.stack("best_reward")[:, -1]
        diversity = run.stack("diversity")[:, -1]
        covered = np.array([_covered(a) for a in run.arrays])
        active = run.stack("active")[:, -1]
        lines.append(
            f"| {run.label} | {len(run.trials)} | {_cell(best, rng, '.3g')} | "
            f"{np.median(best):.3g} [{best.min():.3g}, {best.max():.3g}] | "
            f"{_cell(diversity, rng, '.3f')} | {_cell(covered, rng, '.2f')} | "
            f"{_cell(active, rng, '.2f')} |"
        )
    return "\n".join(lines) + "\n"


@dataclass
class ReproduceResult:
    """Outcome of :func:`reproduce`: per-configuration outcomes, written figures, table path and
    warnings (configurations that learned nothing, see
    :func:`~ladips.experiments.results.untrained_warning`; also noted in the table)."""

    outcomes: list[ExperimentOutcome]
    figures: list[Path]
    table: Path | None
    warnings: list[str] = field(default_factory=list)


def reproduce(
    task: str,
    out: str | os.PathLike,
    *,
    command: str = "",
    restart: bool = False,
    progress: bool = True,
    checkpoint_every: int = 1,
    **overrides: Any,
) -> ReproduceResult:
    """Run the paper's configurations of ``task`` into ``out``, then write figures and table.

    Parameters
    ----------
    task : str
        "reaching" or "table-tennis".
    out : path
        Output folder: ``out/<configuration>/`` run folders, ``out/figures/``, ``out/results.md``.
    command : str
        The command line that made the results (recorded in the table's header).
    restart, progress, checkpoint_every
        As in :func:`~ladips.experiments.runner.run_experiments`.
    **overrides
        Budget fields of the configurations (``trials``, ``iterations``, ``samples``, ``seed``,
        ``workers``, ``task_options``).
    """
    out = Path(out)
    configs = paper_configs(task, **overrides)
    outcomes = run_experiments(
        [(config, out / name) for name, config in configs],
        restart=restart,
        progress=progress,
        checkpoint_every=checkpoint_every,
    )
    runs = [load_run(o.folder) for o in outcomes if o.completed]
    if not runs:
        return ReproduceResult(outcomes, [], None)
    figures = plot_runs(runs, out / "figures", statistics=("mean", "iqm"))
    header = f"# Results of `{command}`\n\n" if command else "# Results\n\n"
    budget = configs[0][1]
    header += (
        f"{budget.trials} trials × {budget.iterations} iterations × {budget.samples} rollouts, "
        f"K = {budget.components}, seed {budget.seed}; final iteration, mean over trials "
        "[95% bootstrap interval].\n\n"
    )
    warnings = [w for w in map(untrained_warning, runs) if w is not None]
    notes = "".join(f"\n**Note:** {w}\n" for w in warnings)
    table = out / "results.md"
    atomic_write_text(table, header + results_table(runs) + notes)
    return ReproduceResult(outcomes, figures, table, warnings)
