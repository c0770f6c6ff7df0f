"""Figures of one or several runs (matplotlib, Agg canvas, PNG and SVG, atomic writes).

* :func:`plot_trajectories` — the scene of a task that draws one
  (:class:`~ladips.tasks.protocol.DrawsScene`; reaching: paper Fig. 2 left, the arm at its start pose,
  the reaching points and the mean end-effector path of every active sub-policy of one trial's final
  policy), one panel per run;
* :func:`plot_curve` — a learning curve per run, the mean over trials with a 95% bootstrap band
  (rliable style), several runs overlaid with a legend. Reward curves use the axis the task declares
  (:class:`~ladips.tasks.protocol.DeclaresRewardAxis`, stored with the results; reaching and the toy
  tasks: −reward on a log axis), other curves a linear axis; ``policy_reward`` is drawn for tasks
  whose per-sub-policy evaluation reports the average reward of the whole policy under that name
  (table tennis: paper Fig. 2 right);
* :func:`plot_runs` — every figure of a list of runs into a folder.

Only the object-oriented API is used (``matplotlib.figure.Figure``), so no global backend or pyplot
state is touched.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._io import atomic_write_figure
from .figures import CURVES, FIGURES, FORMATS, figure_paths
from .labels import axis_label, value_text, values_label
from .results import RunResults
from .stats import bootstrap_ci
from .sweep import axis_values, load_sweep_results, sort_key

if TYPE_CHECKING:  # matplotlib is optional (ladips[plot]): imported on first use
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "CURVES",
    "FIGURES",
    "FORMATS",
    "check_trial",
    "figure_paths",
    "plot_curve",
    "plot_runs",
    "plot_trajectories",
    "save_figure",
]


def _figure(width: float = 6.0, height: float = 4.0) -> Figure:
    """A matplotlib Figure (object-oriented API, Agg canvas)."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise ImportError("figures need matplotlib: pip install 'ladips[plot]'") from None

    return Figure(figsize=(width, height), layout="constrained")


def save_figure(
    fig: Figure, stem: str | os.PathLike, formats: Sequence[str] = FORMATS
) -> list[Path]:
    """Save ``fig`` as ``stem.png`` and ``stem.svg`` (atomically); return the paths."""
    paths = []
    for fmt in formats:
        metadata = {"Date": None} if fmt == "svg" else None
        paths.append(
            atomic_write_figure(f"{stem}.{fmt}", fig, format=fmt, dpi=150, metadata=metadata)
        )
    return paths


def plot_curve(
    runs: Sequence[RunResults],
    key: str,
    ax: Axes,
    *,
    ylabel: str | None = None,
    scale: str = "linear",
    rng: np.random.Generator | None = None,
    statistic: str = "mean",
    x: str = "iteration",
) -> bool:
    """Draw curve ``key`` of every run on ``ax``: mean (or IQM) over trials and 95% bootstrap band.

    Iterations where no trial has a value (between the evaluations of ``eval_every > 1``) are left
    out.

    Parameters
    ----------
    runs : sequence of RunResults
    key : str
        Per-iteration scalar metric (e.g. ``best_reward``, ``diversity``).
    ax : matplotlib Axes
    scale : {"linear", "log-negative", "symlog"}
        ``log-negative`` plots −value on a log axis if every value is negative, else falls back to
        symlog.
    rng : numpy.random.Generator, optional
        For the bootstrap; default a fixed seed, so figures are reproducible.
    statistic : {"mean", "iqm"}
        Aggregate over trials (:func:`~ladips.experiments.stats.bootstrap_ci`).
    x : {"iteration", "rollouts"}
        The horizontal axis: iterations, or the learning rollouts so far (mean over trials,
        :meth:`~ladips.experiments.results.RunResults.rollouts`) — the axis on which learners with
        different batches compare.

    Returns
    -------
    drawn : bool
        False if no run has finite values of ``key``.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    series = [(run, run.stack(key).astype(float)) for run in runs if run.has(key)]
    series = [(run, v) for run, v in series if v.ndim == 2 and np.isfinite(v).any()]
    if not series:
        return False
    negate = scale == "log-negative" and all(np.nanmax(v) < 0 for _, v in series)
    if x not in ("iteration", "rollouts"):
        raise ValueError(f"x must be 'iteration' or 'rollouts', got {x!r}")
    for k, (run, values) in enumerate(series):
        keep = np.isfinite(values).any(axis=0)
        steps = run.rollouts().mean(axis=0) if x == "rollouts" else np.arange(1, keep.size + 1)
        values = values[:, keep]
        mean, low, high = bootstrap_ci(-values if negate else values, rng, statistic=statistic)
        color = f"C{k % 10}"
        marker = "o" if values.shape[1] == 1 else None  # one evaluation: a point, not a line
        legend = f"{run.label} ({values.shape[0]} trials)"
        ax.plot(steps[keep], mean, color=color, marker=marker, label=legend)
        ax.fill_between(steps[keep], low, high, color=color, alpha=0.25, linewidth=0)
    label = (ylabel or key) + (", IQM over trials" if statistic == "iqm" else "")
    if negate:
        ax.set_yscale("log")
        label = f"−({label})"
    elif scale in ("log-negative", "symlog"):
        finite = np.concatenate([np.abs(v[np.isfinite(v)]) for _, v in series])
        positive = finite[finite > 0]
        ax.set_yscale("symlog", linthresh=float(positive.min()) if positive.size else 1.0)
    ax.set_xlabel("learning rollouts" if x == "rollouts" else "iteration")
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return True


def check_trial(runs: Sequence[RunResults], trial: int | None) -> None:
    """Raise ValueError unless trial index ``trial`` (None: any) is finished in every run."""
    for run in runs:
        run.position(trial)


_SCENE_KEYS = {  # current name -> name in results written before the Scene protocol
    "scene_outline": "scene_arm",
    "scene_targets": "scene_points",
}


def _scene_array(arrays: dict[str, np.ndarray], key: str) -> np.ndarray | None:
    value = arrays.get(key)
    return arrays.get(_SCENE_KEYS[key]) if value is None else value


def _draw_scene(ax: Axes, run: RunResults, k: int) -> list[np.ndarray]:
    """Draw the scene of the ``k``-th finished trial of ``run`` into ``ax``; return the drawn
    points (for the common axis limits)."""
    from matplotlib.patches import Circle

    extent = []
    arrays = run.arrays[k]
    key = run.presentation.get("scene_key", {})
    outline = _scene_array(arrays, "scene_outline")
    if outline is not None:
        ax.plot(
            outline[:, 0],
            outline[:, 1],
            "-o",
            color="0.6",
            lw=4,
            ms=5,
            zorder=1,
            label=key.get("outline"),
        )
        extent.append(outline)
    active = np.flatnonzero(arrays["final_active"])
    poses = arrays.get("scene_poses")  # (K, F, M, 2): paper Fig. 2 left, grey over time
    if poses is not None:
        shades = np.linspace(0.8, 0.3, poses.shape[1])
        for j in active:
            for pose, shade in zip(poses[j], shades, strict=True):
                ax.plot(pose[:, 0], pose[:, 1], "-", color=str(shade), lw=0.8, zorder=1.5)
            extent.append(poses[j].reshape(-1, 2))
    for n, j in enumerate(active):
        path = arrays["trajectories"][j]
        label = key.get("paths") if n == 0 else None
        ax.plot(path[:, 0], path[:, 1], color=f"C{j % 10}", lw=1.5, zorder=2, label=label)
        extent.append(path)
    points = _scene_array(arrays, "scene_targets")
    radius = float(arrays.get("scene_target_radius", 0.1))  # 0.1 m: results before Scene
    if points is not None:
        extent.append(points)
        for p, point in enumerate(points):
            last = p == len(points) - 1
            color = "red" if last else "black"
            label = key.get("last_target") if last else key.get("targets") if p == 0 else None
            ax.plot(*point, "o", color=color, ms=6, zorder=3, label=label)
            if radius > 0:
                circle = key.get("circles") if p == 0 else None
                ax.add_patch(
                    Circle(point, radius, fill=False, color=color, lw=0.8, ls="--", label=circle)
                )
    ax.set_title(
        f"{run.label}\ntrial {run.trials[k]}: {active.size} active "
        + ("sub-policy" if active.size == 1 else "sub-policies"),
        fontsize="medium",
    )
    unit = run.presentation.get("scene_unit", "m")
    ax.set_xlabel(f"x [{unit}]" if unit else "x")
    ax.grid(True, alpha=0.3)
    return extent


def plot_trajectories(
    runs: Sequence[RunResults], ax_row: Sequence[Axes], trial: int | None = None
) -> bool:
    """The task's scene (:class:`~ladips.tasks.protocol.Scene`), one panel per run: the outline in
    grey (reaching: the arm at its start pose), the scene's ``poses`` of each active sub-policy in
    shades of grey, light early and dark late (stored as ``scene_poses``; reaching: the arm over
    time, paper Fig. 2 left), the targets (black, the last red, dashed circles of
    the scene's radius), and the path of each active sub-policy of the final policy of trial
    ``trial`` (its index; default: each run's first finished trial; one colour per sub-policy, same
    axes in every panel).

    Returns False (and draws nothing) if the runs did not store a scene.

    Raises
    ------
    ValueError
        If trial ``trial`` is not finished in every run.
    """
    check_trial(runs, trial)
    if not all(run.has("trajectories") for run in runs):
        return False
    extent = []
    for ax, run in zip(ax_row, runs, strict=True):
        extent += _draw_scene(ax, run, run.position(trial))
    unit = runs[0].presentation.get("scene_unit", "m")
    ax_row[0].set_ylabel(f"y [{unit}]" if unit else "y")
    low, high = (
        np.min([e.min(axis=0) for e in extent], 0),
        np.max([e.max(axis=0) for e in extent], 0),
    )
    pad = 0.1
    for ax in ax_row:
        ax.set_xlim(low[0] - pad, high[0] + pad)
        ax.set_ylim(low[1] - pad, high[1] + pad)
        ax.set_aspect("equal")
    handles, labels = ax_row[0].get_legend_handles_labels()
    if labels:  # the scene's key (Scene.key), once for the figure, below the panels
        ax_row[0].figure.legend(handles, labels, loc="outside lower center", fontsize="small")
    return True


def plot_runs(
    runs: Sequence[RunResults],
    out: str | os.PathLike,
    *,
    trial: int | None = None,
    statistics: Sequence[str] = ("mean",),
) -> list[Path]:
    """Write every figure of ``runs`` into folder ``out``; return the written paths.

    Figures: ``trajectories`` (if the task stores them; of trial index ``trial``, default each run's
    first finished trial) and one per curve of :data:`CURVES` that the runs have (``best_reward``,
    ``diversity``, ``mean_reward``, ``policy_reward``, ``active``, ``test_reward``,
    ``test_success``, ``tell_K``) and aggregate of ``statistics`` ("mean" and/or "iqm"; the IQM
    curves are named ``<curve>_iqm``), each as PNG and SVG. The curves are drawn over the learning
    rollouts if a run's batch varies (a learner that chooses its contexts records ``rollouts``),
    else over iterations.
    """
    if not runs:
        raise ValueError("runs: nothing to plot")
    check_trial(runs, trial)
    out = Path(out)
    written: list[Path] = []
    fig = _figure(3.5 * len(runs), 5.5)  # the panels and the key below them
    axes = fig.subplots(1, len(runs), squeeze=False)[0]
    if plot_trajectories(runs, axes, trial=trial):
        written += save_figure(fig, out / "trajectories")
    reward_axis = runs[0].presentation["reward_axis"]
    x = "rollouts" if any(run.has("rollouts") for run in runs) else "iteration"
    for statistic in statistics:
        for key, (label, scale) in CURVES.items():
            scale = reward_axis if scale == "reward" else scale
            fig = _figure()
            ax = fig.add_subplot()
            if plot_curve(runs, key, ax, ylabel=label, scale=scale, statistic=statistic, x=x):
                written += save_figure(fig, out / (key if statistic == "mean" else f"{key}_iqm"))
    return written


# ---------------------------------------------------------------------------------------- sweeps

__all__ += ["SWEEP_METRICS", "plot_qd_map", "plot_sweep", "sweep_metric"]

SWEEP_METRICS = {
    "best_reward": "best sub-policy reward",
    "diversity": "diversity distance",
    "covered": "reaching points covered",
    "active": "active sub-policies",
}
"""Final metrics :func:`plot_sweep` draws against the swept names, when the runs have them: the
final best-sub-policy reward, the task's summary metrics (reaching: ``diversity``, ``covered``;
another task's own summary metrics are drawn too, labelled from its presentation) and the active
sub-policies."""


def sweep_metric(run: RunResults, name: str) -> np.ndarray | None:
    """Final value of metric ``name`` per finished trial of ``run``, shape (n_trials,), or None.

    ``best_reward`` and ``active``: their last iteration; any other name: the task's summary metric
    ``summary_<name>``, else the last iteration of the per-iteration array ``name``.
    """
    for key, last in ((f"summary_{name}", False), (name, True)):
        if name in ("best_reward", "active") and not last:
            continue
        if run.has(key):
            values = run.stack(key).astype(float)
            if last:
                if values.ndim != 2:
                    return None
                values = values[:, -1]
            return values if values.ndim == 1 else None
    return None


def _sweep_metrics(runs: Sequence[tuple[dict[str, Any], RunResults]]) -> dict[str, str]:
    """name -> axis label of the final metrics every run of the sweep has."""
    names = dict(SWEEP_METRICS)
    for _, run in runs:
        for shown in run.presentation.get("summary", []):
            names.setdefault(shown["name"], shown.get("label", shown["name"]))
    return {
        name: label
        for name, label in names.items()
        if all(sweep_metric(run, name) is not None for _, run in runs)
    }


def _negate_reward(runs: Sequence[tuple[dict[str, Any], RunResults]]) -> bool:
    """Whether rewards are drawn as −reward on a log axis (the task's ``log-negative`` axis, all
    final rewards negative)."""
    axis = runs[0][1].presentation.get("reward_axis")
    best = [sweep_metric(run, "best_reward") for _, run in runs]
    return axis == "log-negative" and all(b is not None and np.all(b < 0) for b in best)


def _ci(values: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return (np.nan, np.nan, np.nan)
    mean, low, high = bootstrap_ci(values, rng)
    return float(mean), float(low), float(high)


def _group_runs(
    runs: Sequence[tuple[dict[str, Any], RunResults]], axis: str, axes: Sequence[str]
) -> dict[str, list[tuple[Any, RunResults]]]:
    """Series of one figure: label of the other swept values -> [(value of ``axis``, run)]."""
    groups: dict[str, list[tuple[Any, RunResults]]] = {}
    for values, run in runs:
        if axis not in values:
            continue
        rest = {key: values[key] for key in axes if key != axis and key in values}
        groups.setdefault(values_label(rest) or "all", []).append((values[axis], run))
    return groups


def plot_sweep(
    folder: str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    rng: np.random.Generator | None = None,
) -> list[Path]:
    """Figures of a sweep folder (:func:`~ladips.experiments.sweep.run_sweep`) into ``out``
    (default ``folder/figures``); return the written paths.

    * ``sweep_<metric>_vs_<name>`` — per swept name and final metric (:data:`SWEEP_METRICS` the runs
      have), the mean over trials with its 95% bootstrap interval against the swept values, one
      series per combination of the other swept values;
    * ``qd_map`` — with a reward and a diversity metric, :func:`plot_qd_map`.

    Configurations without a finished trial are left out (a partly run sweep can be drawn).
    """
    axes, runs = load_sweep_results(folder)
    out = Path(folder) / "figures" if out is None else Path(out)
    rng = np.random.default_rng(0) if rng is None else rng
    metrics = _sweep_metrics(runs)
    negate = _negate_reward(runs)
    written: list[Path] = []
    for axis in axes:
        order = axis_values(runs, axis)
        position = {json.dumps(v): k for k, v in enumerate(order)}
        groups = _group_runs(runs, axis, axes)
        for name, label in metrics.items():
            fig = _figure(6.0, 4.0)
            ax = fig.add_subplot()
            _sweep_series(ax, groups, position, name, name == "best_reward" and negate, rng)
            ax.set_xticks(range(len(order)), [value_text(v) for v in order])
            ax.set_xlabel(axis_label(axis))
            ylabel = f"final {label}"
            if name == "best_reward" and negate:
                ax.set_yscale("log")
                ylabel = f"−(final {label}), lower is better"
            ax.set_ylabel(ylabel + "\nmean, 95% bootstrap interval")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize="small")
            stem = f"sweep_{name}_vs_{axis.rsplit('.', 1)[-1]}"
            written += save_figure(fig, out / stem)
    if "best_reward" in metrics and "diversity" in metrics:
        fig = _figure(7.0, 5.0)
        plot_qd_map(runs, axes, fig.add_subplot(), rng=rng)
        written += save_figure(fig, out / "qd_map")
    return written


def _sweep_series(
    ax: Any,
    groups: dict[str, list[tuple[Any, RunResults]]],
    position: dict[str, int],
    name: str,
    negate: bool,
    rng: np.random.Generator,
) -> None:
    """One series per group: metric ``name`` (negated if ``negate``) against the swept value, the
    mean over trials with its 95% bootstrap interval; the groups side by side."""
    width = 0.5 / max(1, len(groups))
    for g, (series, members) in enumerate(groups.items()):
        members = sorted(members, key=lambda m: position[json.dumps(m[0])])
        x, mean, low, high = [], [], [], []
        for value, run in members:
            values = sweep_metric(run, name)
            assert values is not None  # _sweep_metrics keeps the metrics every run has
            if negate:
                values = -values
            m, lo, hi = _ci(values, rng)
            x.append(position[json.dumps(value)] + (g - (len(groups) - 1) / 2) * width)
            mean.append(m)
            low.append(m - lo)
            high.append(hi - m)
        n = min(len(run.trials) for _, run in members)
        ax.errorbar(
            x,
            mean,
            yerr=[low, high],
            marker="o",
            capsize=3,
            color=f"C{g % 10}",
            label=f"{series} (≥{n} trials)" if len(groups) > 1 else f"{n}+ trials",
        )


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def plot_qd_map(
    runs: Sequence[tuple[dict[str, Any], RunResults]],
    axes: Sequence[str],
    ax: Any,
    *,
    rng: np.random.Generator | None = None,
    quality: str = "best_reward",
    diversity: str = "diversity",
) -> None:
    """The quality–diversity map of a sweep: per configuration the final best-sub-policy reward
    against the final diversity distance (mean over trials, 95% bootstrap intervals in both
    directions); colour: the first swept name (e.g. α), marker: the others (e.g. K), points of one
    marker joined in the order of the first name.

    Both axes point to "better": the diversity distance (0 = every reaching point reached by some
    sub-policy) decreases to the right, and a negative reward is drawn as −reward on a log axis that
    decreases upwards.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    negate = _negate_reward(runs)
    first = axes[0] if axes else None
    colours_of = axis_values(runs, first) if first is not None else []
    rest = [a for a in axes if a != first]
    cmap = _colormap(len(colours_of))
    markers_of = _qd_points(
        runs, ax, rng, first, colours_of, rest, cmap, quality, diversity, negate
    )
    if negate:
        ax.set_yscale("log")
    ax.invert_xaxis()
    if negate:
        ax.invert_yaxis()
    dlabel = "final diversity distance (0 = every reaching point reached) → more diverse"
    qlabel = "final best sub-policy reward"
    ax.set_xlabel(dlabel)
    ax.set_ylabel(f"−({qlabel}), log scale ↑ better" if negate else f"{qlabel} ↑ better")
    handles = _qd_handles(first, colours_of, cmap, markers_of)
    trials = sorted({len(run.trials) for _, run in runs})
    n = f"{trials[0]}" if len(trials) == 1 else f"{trials[0]}–{trials[-1]}"
    config = runs[0][1].config
    ax.set_title(
        f"Quality–diversity map: {n} trials × {config.iterations} iterations × "
        f"{config.samples} rollouts per point\nmean and 95% bootstrap intervals; dashed: same "
        + (", ".join(axis_label(a) for a in rest) or "sweep"),
        fontsize="medium",
    )
    ax.grid(True, alpha=0.3, which="both")
    if handles:
        ax.legend(handles=handles, fontsize="small", ncol=2, loc="best")


def _qd_points(
    runs: Sequence[tuple[dict[str, Any], RunResults]],
    ax: Any,
    rng: np.random.Generator,
    first: str | None,
    colours_of: list[Any],
    rest: list[str],
    cmap: Any,
    quality: str,
    diversity: str,
    negate: bool,
) -> dict[str, str]:
    """Draw one point with its intervals per configuration and the dashed lines joining the
    points of one marker; return marker group -> marker."""
    markers_of: dict[str, str] = {}
    joined: dict[str, list[tuple[int, float, float]]] = {}
    for values, run in sorted(runs, key=lambda r: [sort_key(r[0].get(a)) for a in rest]):
        q = sweep_metric(run, quality)
        d = sweep_metric(run, diversity)
        if q is None or d is None:
            continue
        q = -q if negate else q
        qm, qlo, qhi = _ci(q, rng)
        dm, dlo, dhi = _ci(d, rng)
        c = next(
            (k for k, v in enumerate(colours_of) if first is not None and v == values.get(first)),
            0,
        )
        group = values_label({a: values[a] for a in rest if a in values}) or "all"
        marker = markers_of.setdefault(group, _MARKERS[len(markers_of) % len(_MARKERS)])
        ax.errorbar(
            dm,
            qm,
            xerr=[[dm - dlo], [dhi - dm]],
            yerr=[[qm - qlo], [qhi - qm]],
            marker=marker,
            ms=7,
            color=cmap(c),
            ecolor=cmap(c),
            elinewidth=1,
            capsize=2,
            mec="black",
            mew=0.6,
            zorder=3,
        )
        joined.setdefault(group, []).append((c, dm, qm))
    for pts in joined.values():
        pts.sort()
        ax.plot([p[1] for p in pts], [p[2] for p in pts], color="0.7", lw=0.8, ls="--", zorder=1)
    return markers_of


def _qd_handles(
    first: str | None, colours_of: list[Any], cmap: Any, markers_of: dict[str, str]
) -> list[Any]:
    """The legend of the map: a colour per value of the first swept name, a marker per group."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            ms=7,
            color=cmap(k),
            mec="black",
            mew=0.6,
            label=f"{axis_label(first)} = {value_text(v)}",
        )
        for k, v in enumerate(colours_of)
        if first is not None
    ]
    handles += [
        Line2D([], [], ls="", marker=m, ms=7, color="white", mec="black", label=group)
        for group, m in markers_of.items()
        if group != "all"
    ]
    return handles


def _colormap(n: int) -> Any:
    """``k -> colour`` for ``n`` ordered values (viridis, the ends kept readable)."""
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return lambda k: cmap(0.1 + 0.8 * (k / max(1, n - 1)))
