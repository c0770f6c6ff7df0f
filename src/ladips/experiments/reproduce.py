"""The paper's experiments: configurations, one command to run them, figures and a table.

The configurations of a task are part of its registration (``paper=`` of
:func:`~ladips.experiments.registry.register_task`), so ``ladips reproduce NAME`` works for every
registered task that declares them. Reaching (paper Fig. 2): HiREPS (ε = 0.5, κ = 0.98), LaDiPS
α = ln 1 and LaDiPS α = ln 9.9 (ξ = 1, ε = 0.5, h = 2), K = 10, 20 trials × 100 iterations × 500
rollouts. Table tennis (registered once ``ladips.tasks.TableTennis`` exists): LaDiPS (K = 8,
ξ = 0.5, ε = 0.01, h = 3, α = ln 3, 50 rollouts per iteration, reuse ≤ 1000) against HiREPS,
10 trials. The obstacle reacher (``ladips reproduce svsl-obstacle``, issue 17): SVSL as the task registers
it (27 component additions × 250 iterations, β = 0.2) and with the authors' settings (20 additions ×
350, β = 1, random starts), LaDiPS (K = 10, α = ½ ln 10, ξ = 0.3, h = 0.5), HiREPS (K = 10)
and contextual MORE (ξ = 0.1) at ≈ 760k–775k rollouts, 5 trials, compared on the test performance
(success rate and reward of 1,000 uniform targets as the policy plays) over rollouts. Table tennis
with SVSL (``ladips reproduce svsl-table-tennis``, issue 17; the task ``table-tennis-arrival``, whose
context is the arrival offset): SVSL (8 components × 100 iterations, β = 0.2, ε_θ = 0.05,
53,312 rollouts), LaDiPS and HiREPS at 100 × 500 and at the paper's 100 × 50, 5 trials.

A registration's configurations are reproduced under its ``paper_name`` (default the task's
name). Budget overrides (``trials``, ``iterations``, ``samples``) apply to every configuration but
those of a learner that chooses its contexts: its schedule (its hyper-parameters) fixes its
iterations and rollouts.

:func:`reproduce` runs every configuration into ``OUT/<name>/`` (resumable like ``ladips run``) on one
executor, then writes ``OUT/figures/`` and the Markdown table ``OUT/results.md``
(:func:`results_table`, which works for any runs, also of a user's task: ``ladips table DIR...``):
final mean and 95% bootstrap interval of the best-sub-policy reward, the task's own summary metrics
(:class:`~ladips.tasks.protocol.ReportsSummary`; reaching: the diversity distance and the reaching
points covered within 0.1 m) and the active sub-policies; then, for tasks with summary metrics, the
same columns per trial (:func:`trial_table`).

Task figures: a task with :class:`DrawsFigures` draws its own pictures of a run's final policy (table
tennis: paper Fig. 3 and an animation of learned strokes), into ``OUT/figures/<configuration>_*``.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_write_text
from ..learners.base import chooses_contexts
from ..tasks.protocol import DrawsFigures
from .config import ExperimentConfig
from .factory import build_task
from .plots import plot_runs
from .registry import TASKS
from .results import RunResults, load_run, untrained_warning
from .runner import ExperimentOutcome, run_experiments
from .stats import bootstrap_ci

__all__ = [
    "ReproduceResult",
    "budget_table",
    "paper_configs",
    "paper_task",
    "paper_tasks",
    "reproduce",
    "results_table",
    "trial_table",
]


def _paper_names() -> dict[str, str]:
    """``ladips reproduce`` name -> registered task, for the tasks that declare configurations."""
    return {entry.paper_name or name: name for name, entry in TASKS.items() if entry.paper}


def paper_tasks() -> list[str]:
    """The names of the registered tasks' configurations (``ladips reproduce`` choices: the task's
    ``paper_name``, default its name)."""
    return sorted(_paper_names())


def paper_task(name: str) -> str:
    """The registered task of the ``ladips reproduce`` name ``name`` ("svsl-obstacle" → "obstacle").

    Raises
    ------
    ValueError
        If no task declares configurations under ``name``.
    """
    names = _paper_names()
    if name not in names:
        raise ValueError(f"task must be one of {sorted(names)}, got {name!r}")
    return names[name]


_SCHEDULED = ("iterations", "samples")
"""Budget fields a learner that chooses its contexts takes from its schedule."""


def paper_configs(task: str = "reaching", **overrides: Any) -> list[tuple[str, ExperimentConfig]]:
    """The configurations reproduced as ``task`` (:func:`paper_task`) with budget fields changed by
    ``overrides`` (``trials``, ``iterations``, ``samples``, ``seed``, ``workers``,
    ``task_options``, …: they replace a configuration's own value); ``iterations`` and ``samples``
    leave a learner that chooses its contexts alone (its schedule fixes them)."""
    name = paper_task(task)
    configs = []
    for folder, fields in TASKS[name].paper:
        given = dict(overrides)
        if chooses_contexts(ExperimentConfig(task=name, **fields).learner_entry.load()):
            for key in _SCHEDULED:
                given.pop(key, None)
        configs.append((folder, ExperimentConfig(task=name, **{**fields, **given})))
    return configs


def _cell(values: np.ndarray, seed: int, row: int, column: str, fmt: str) -> str:
    """mean [95 % bootstrap interval] of ``values``; the resampling of each cell is seeded by the
    table's seed, the row and the column's name, so a cell does not depend on the other columns."""
    values = np.asarray(values, dtype=float)
    if not np.isfinite(values).any():
        return "n/a"
    rng = np.random.default_rng([seed, row, zlib.crc32(column.encode())])
    mean, low, high = bootstrap_ci(values, rng)
    return f"{mean:{fmt}} [{low:{fmt}}, {high:{fmt}}]"


def _summary_columns(runs: list[RunResults]) -> dict[str, dict[str, str]]:
    """name -> {"label", "format"} of the summary metrics of any run, in first-seen order."""
    columns: dict[str, dict[str, str]] = {}
    for run in runs:
        for shown in run.presentation.get("summary", []):
            columns.setdefault(shown["name"], shown)
    return columns


def results_table(runs: list[RunResults], *, seed: int = 0) -> str:
    """Markdown table of the final results of ``runs``: mean [95% bootstrap interval] over trials,
    and for the best sub-policy reward also the median and the range over trials (a few stalled
    trials can dominate a mean of rewards that span orders of magnitude); then one column per
    summary metric the runs' task reports (``n/a`` for a run without it) and the active
    sub-policies. ``seed`` seeds the bootstrap (each cell its own stream, :func:`_cell`)."""
    columns = _summary_columns(runs)
    header = ["configuration", "trials", "best sub-policy reward", "median [worst, best trial]"]
    header += [shown["label"] for shown in columns.values()] + ["active sub-policies"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row, run in enumerate(runs):
        best = run.stack("best_reward")[:, -1]
        cells = [
            run.label,
            str(len(run.trials)),
            _cell(best, seed, row, "best_reward", ".3g"),
            f"{np.median(best):.3g} [{best.min():.3g}, {best.max():.3g}]",
        ]
        for name, shown in columns.items():
            key = f"summary_{name}"
            values = run.stack(key) if run.has(key) else np.full(len(run.trials), np.nan)
            cells.append(_cell(values, seed, row, key, shown.get("format", ".3g")))
        cells.append(_cell(run.stack("active")[:, -1], seed, row, "active", ".2f"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def trial_table(runs: list[RunResults]) -> str:
    """Markdown table of every finished trial's summary metrics (one row per trial and run); empty
    if the runs' task reports none."""
    columns = _summary_columns(runs)
    if not columns:
        return ""
    header = ["configuration", "trial", *(shown["label"] for shown in columns.values())]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for run in runs:
        for k, index in enumerate(run.trials):
            cells = [run.label, str(index)]
            for name, shown in columns.items():
                value = run.arrays[k].get(f"summary_{name}")
                cells.append(
                    "n/a" if value is None else f"{float(value):{shown.get('format', '.3g')}}"
                )
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def budget_table(runs: list[RunResults]) -> str:
    """Markdown table of what each run spent per trial: iterations, learning rollouts (median
    [min, max] over trials: a learner that chooses its contexts varies its batch) and wall time in
    seconds (median [min, max]; from ``result.json``, not reproducible)."""
    header = ["configuration", "K at start", "iterations", "rollouts per trial", "wall time [s]"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for run in runs:
        rollouts = run.rollouts()[:, -1]
        wall = np.array([sum(m.get("wall_time", [])) for m in run.meta])
        cells = [
            run.label,
            str(run.config.components),
            str(run.config.iterations),
            f"{np.median(rollouts):.0f} [{rollouts.min():.0f}, {rollouts.max():.0f}]",
            f"{np.median(wall):.1f} [{wall.min():.1f}, {wall.max():.1f}]",
        ]
        lines.append("| " + " | ".join(cells) + " |")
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
    animate: bool = True,
    **overrides: Any,
) -> ReproduceResult:
    """Run the paper's configurations of ``task`` into ``out``, then write figures and table.

    Parameters
    ----------
    task : str
        A name of :func:`paper_tasks` ("reaching", "table-tennis", "svsl-obstacle",
        "svsl-table-tennis").
    out : path
        Output folder: ``out/<configuration>/`` run folders, ``out/figures/``, ``out/results.md``.
    command : str
        The command line that made the results (recorded in the table's header).
    restart, progress, checkpoint_every
        As in :func:`~ladips.experiments.runner.run_experiments`.
    animate : bool
        Let a task with :class:`DrawsFigures` also write its animations.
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
    figures += _task_figures(runs, out / "figures", animate)
    warnings = [w for w in map(untrained_warning, runs) if w is not None]
    table = out / "results.md"
    atomic_write_text(table, _results_text(command, [c for _, c in configs], runs, warnings))
    return ReproduceResult(outcomes, figures, table, warnings)


def _task_figures(runs: list[RunResults], out: Path, animate: bool) -> list[Path]:
    """The pictures a task with :class:`DrawsFigures` draws of each run's final policy."""
    task = build_task(runs[0].config)
    if not isinstance(task, DrawsFigures):
        return []
    figures: list[Path] = []
    for run in runs:
        figures += task.draw_figures(
            run.final_policy(),
            out,
            np.random.default_rng(run.config.seed),
            prefix=f"{run.folder.name}_",
            animate=animate,
            title=f"{run.label}, trial {run.trials[0]}",
        )
    return figures


def _results_text(
    command: str, configs: list[ExperimentConfig], runs: list[RunResults], warnings: list[str]
) -> str:
    """``results.md``: the command and the budget, :func:`results_table`, the warnings, for tasks
    with summary metrics :func:`trial_table`, and :func:`budget_table`."""
    header = f"# Results of `{command}`\n\n" if command else "# Results\n\n"
    budget = configs[0]
    if len({(c.components, c.iterations, c.samples) for c in configs}) == 1:
        header += (
            f"{budget.trials} trials × {budget.iterations} iterations × {budget.samples} "
            f"rollouts, K = {budget.components}, seed {budget.seed}; "
        )
    else:
        header += f"{budget.trials} trials, seed {budget.seed}, budgets under *Budget*; "
    header += "final iteration, mean over trials [95% bootstrap interval].\n\n"
    notes = "".join(f"\n**Note:** {w}\n" for w in warnings)
    per_trial = trial_table(runs)
    if per_trial:
        per_trial = "\n## Per trial\n\n" + per_trial
    spent = "\n## Budget\n\n" + budget_table(runs)
    return header + results_table(runs) + notes + per_trial + spent
