"""Sweeps: a grid or a list of configurations × trials, one run folder each, on any backend.

A sweep file (JSON, or TOML — read with :mod:`tomllib`) names a base configuration and the values to
sweep::

    # sweeps/qd_map.toml — the quality–diversity map of α and K on reaching
    out = "runs/qd_map"              # optional; default runs/sweep_<file name>

    [base]                           # any ExperimentConfig field
    task = "reaching"
    algorithm = "ladips"
    trials = 4
    iterations = 30
    task_options = { tracking = "dynamics" }

    [grid]                           # the Cartesian product, first key varying slowest
    alpha = ["ln1", "ln2", "ln4", "ln6", "ln9.9"]
    components = [5, 10, 20]

or, instead of (or besides) ``grid``, ``points = [{alpha = "ln1", components = 5}, ...]``, a list of
single configurations. A swept name is a configuration field (``components``, ``samples``, ``seed``,
…), a hyper-parameter of the algorithm (``alpha``, ``xi``; or ``params.alpha``) or a task option
(``tracking``; or ``task_options.tracking``). A combination the learner or the task refuses (α > ln K
for LaDiPS: ln 6 and ln 9.9 with K = 5) is left out with the reason (:attr:`Sweep.invalid`;
``skip_invalid = false`` makes it an error).

:func:`run_sweep` runs every configuration's trials into ``OUT/<name>/`` (``alpha=ln9.9_components=10``)
on one executor — so one progress bar covers the whole sweep, also on a cluster — and writes
``OUT/sweep.json`` (the sweep file's contents, the swept names and every point's folder and values).
Started again, it skips every complete trial and resumes the unfinished ones from their checkpoints.
:func:`load_sweep_results` reads a sweep folder back; ``ladips plot OUT`` draws it
(:func:`~ladips.experiments.plots.plot_sweep`).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .._io import atomic_write_json
from .._validation import suggest
from .config import ConfigError, ExperimentConfig, parse_real
from .factory import check_available
from .labels import values_label
from .results import ResultFileError, RunResults, load_run, read_json
from .runner import ExperimentOutcome, run_experiments

__all__ = [
    "SWEEP_JSON",
    "Sweep",
    "SweepOutcome",
    "SweepPoint",
    "axis_values",
    "is_sweep_folder",
    "load_sweep",
    "load_sweep_results",
    "run_sweep",
    "sort_key",
    "sweep_from_dict",
]

SWEEP_JSON = "sweep.json"
_FORMAT = "ladips.Sweep/1"
_KEYS = ("base", "grid", "points", "out", "skip_invalid")
_SECTIONS = ("params", "task_options")


@dataclass(frozen=True)
class SweepPoint:
    """One configuration of a sweep.

    Attributes
    ----------
    name : str
        Its folder name under the sweep's output folder (``alpha=ln9.9_components=10``).
    values : dict
        Swept name -> value as written in the sweep file.
    config : ExperimentConfig
    """

    name: str
    values: dict[str, Any]
    config: ExperimentConfig


@dataclass
class Sweep:
    """A parsed sweep file.

    Attributes
    ----------
    axes : list of str
        The swept names, in the file's order.
    points : list of SweepPoint
        The valid configurations.
    invalid : list of (dict, str)
        The combinations left out, with the reason.
    spec : dict
        The file's contents.
    out : Path or None
        The output folder the file names.
    """

    axes: list[str]
    points: list[SweepPoint]
    invalid: list[tuple[dict[str, Any], str]] = field(default_factory=list)
    spec: dict[str, Any] = field(default_factory=dict)
    out: Path | None = None

    @property
    def trials(self) -> int:
        """Trials of all configurations together."""
        return sum(int(p.config.trials or 0) for p in self.points)


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did: one :class:`~ladips.experiments.runner.ExperimentOutcome` per
    point (completed trials, the ones found complete before — ``skipped`` — and failed ones)."""

    folder: Path
    sweep: Sweep
    outcomes: list[ExperimentOutcome]

    @property
    def completed(self) -> int:
        return sum(len(o.completed) for o in self.outcomes)

    @property
    def skipped(self) -> int:
        return sum(len(o.skipped) for o in self.outcomes)

    @property
    def failed(self) -> dict[str, dict[int, str]]:
        """Point name -> {trial index: error} of the failed trials."""
        return {o.folder.name: dict(o.failed) for o in self.outcomes if o.failed}


# ---------------------------------------------------------------------------------------- parsing


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read a sweep file (``.toml``; anything else is read as JSON) and build its configurations.

    Raises
    ------
    ConfigError
        If the file is not valid, names an unknown field or value, or leaves no valid configuration.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"spec: {path}: file not found") from None
    try:
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"spec: {path} is not valid {path.suffix[1:] or 'JSON'}: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"spec: {path} must hold a table/object, got {type(data).__name__}")
    sweep = sweep_from_dict(data)
    if sweep.out is None:
        sweep.out = Path("runs") / f"sweep_{re.sub(r'[^A-Za-z0-9_.-]', '_', path.stem)}"
    return sweep


def _target(key: str, base: ExperimentConfig) -> tuple[str | None, str]:
    """Where swept name ``key`` goes: (None, field), ("params", name) or ("task_options", name)."""
    section, dot, name = key.partition(".")
    if dot:
        if section not in _SECTIONS:
            raise ConfigError(f"grid: {key!r}: prefix must be params. or task_options.")
        return section, name
    names = [f.name for f in fields(ExperimentConfig) if f.name not in _SECTIONS]
    if key in names:
        return None, key
    if key in base.params:
        return "params", key
    if key in base.task_options:
        return "task_options", key
    valid = [*names, *base.params, *base.task_options]
    raise ConfigError(f"grid: unknown name {key!r}{suggest(key, valid)}")


def _show(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _folder(values: Mapping[str, Any]) -> str:
    text = "_".join(f"{key.rsplit('.', 1)[-1]}={_show(v)}" for key, v in values.items())
    return re.sub(r"[^A-Za-z0-9_.=+-]", "_", text) or "base"


def _point_config(base: dict[str, Any], values: Mapping[str, Any], probe: ExperimentConfig) -> Any:
    data = {key: (dict(v) if isinstance(v, Mapping) else v) for key, v in base.items()}
    for key, value in values.items():
        section, name = _target(key, probe)
        if section is None:
            data[name] = value
        else:
            data.setdefault(section, {})
            data[section] = {**data[section], name: value}
    data.setdefault("label", values_label(values))
    return ExperimentConfig.from_dict(data)


def sweep_from_dict(data: Mapping[str, Any]) -> Sweep:
    """Build a :class:`Sweep` from the contents of a sweep file (see the module's description)."""
    unknown = [key for key in data if key not in _KEYS]
    if unknown:
        raise ConfigError(f"spec: unknown key {unknown[0]!r}{suggest(unknown[0], _KEYS)}")
    base = data.get("base", {})
    if not isinstance(base, Mapping):
        raise ConfigError(f"base must be a table of configuration fields, got {base!r}")
    base = dict(base)
    if "label" in base:
        raise ConfigError("base: label is set per configuration by the sweep; leave it out")
    probe = ExperimentConfig.from_dict(base)
    grid = data.get("grid", {})
    listed = data.get("points", [])
    if not isinstance(grid, Mapping):
        raise ConfigError(f"grid must be a table of name -> list of values, got {grid!r}")
    if not isinstance(listed, list) or not all(isinstance(p, Mapping) for p in listed):
        raise ConfigError("points must be a list of tables of name -> value")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"grid: {key} must be a non-empty list of values, got {values!r}")
    combos: list[dict[str, Any]] = (
        [dict(zip(grid, combo, strict=True)) for combo in itertools.product(*grid.values())]
        if grid
        else []
    )
    combos += [dict(p) for p in listed]
    if not combos:
        combos = [{}]
    axes = list(dict.fromkeys(key for combo in combos for key in combo))
    for key in axes:
        _target(key, probe)  # an unknown name is an error even if every combination is invalid
    skip_invalid = data.get("skip_invalid", True)
    if not isinstance(skip_invalid, bool):
        raise ConfigError(f"skip_invalid must be true or false, got {skip_invalid!r}")
    points, invalid, names = [], [], set()
    for values in combos:
        try:
            config = _point_config(base, values, probe)
            check_available(config)
        except ConfigError as err:
            if not skip_invalid:
                raise ConfigError(f"{values_label(values)}: {err}") from None
            invalid.append((values, str(err)))
            continue
        name = _folder(values)
        if name in names:
            raise ConfigError(f"points: two configurations have the folder name {name!r}")
        names.add(name)
        points.append(SweepPoint(name, values, config))
    if not points:
        raise ConfigError(
            "spec: no valid configuration" + (f" ({invalid[0][1]})" if invalid else "")
        )
    out = data.get("out")
    if out is not None and not isinstance(out, str):
        raise ConfigError(f"out must be a folder name, got {out!r}")
    return Sweep(axes, points, invalid, dict(data), None if out is None else Path(out))


# ---------------------------------------------------------------------------------------- running


def _info(sweep: Sweep) -> dict[str, Any]:
    return {
        "format": _FORMAT,
        "spec": sweep.spec,
        "axes": sweep.axes,
        "points": [
            {"name": p.name, "values": p.values, "trial_hash": p.config.trial_hash()}
            for p in sweep.points
        ],
        "invalid": [{"values": v, "reason": why} for v, why in sweep.invalid],
    }


def run_sweep(
    sweep: Sweep,
    out: str | os.PathLike | None = None,
    *,
    backend: str | None = None,
    executor_options: Mapping[str, Any] | None = None,
    workers: int | None = None,
    rollout_workers: int | None = None,
    restart: bool = False,
    progress: bool = True,
    checkpoint_every: int = 1,
    tensorboard: bool | None = None,
    announce: Callable[[str], None] | None = None,
) -> SweepOutcome:
    """Run every trial of every configuration of ``sweep`` into ``out/<point name>/``.

    Parameters
    ----------
    sweep : Sweep
    out : path, optional
        Output folder; default the sweep file's ``out``.
    backend, executor_options, workers, rollout_workers, restart, progress, checkpoint_every
    tensorboard, announce
        As in :func:`~ladips.experiments.runner.run_experiments` (one executor, one progress bar for
        the whole sweep).

    Returns
    -------
    SweepOutcome
        Completed, skipped (complete before) and failed trials per configuration. A failed trial
        does not stop the others.
    """
    folder = Path(out) if out is not None else sweep.out
    if folder is None:
        raise ValueError("out: the sweep names no output folder; pass one")
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(folder / SWEEP_JSON, _info(sweep))
    outcomes = run_experiments(
        [(p.config, folder / p.name) for p in sweep.points],
        backend=backend,
        executor_options=executor_options,
        workers=workers,
        rollout_workers=rollout_workers,
        restart=restart,
        progress=progress,
        checkpoint_every=checkpoint_every,
        tensorboard=tensorboard,
        announce=announce,
    )
    return SweepOutcome(folder, sweep, outcomes)


def is_sweep_folder(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` holds a sweep (its ``sweep.json``)."""
    return (Path(folder) / SWEEP_JSON).is_file()


def load_sweep_results(
    folder: str | os.PathLike,
) -> tuple[list[str], list[tuple[dict[str, Any], RunResults]]]:
    """The swept names and, per configuration with a finished trial, its values and its results.

    Raises
    ------
    ResultFileError
        If ``folder`` has no ``sweep.json``, or no configuration has a finished trial.
    """
    folder = Path(folder)
    info = read_json(folder / SWEEP_JSON)
    if info.get("format") != _FORMAT:
        raise ResultFileError(f"{folder / SWEEP_JSON}: not a sweep file of this ladips version")
    runs = []
    for point in info.get("points", []):
        sub = folder / point["name"]
        if not (sub / "run.json").is_file():
            continue
        run = load_run(sub, require=False)
        if run.trials:
            runs.append((dict(point["values"]), run))
    if not runs:
        raise ResultFileError(f"{folder}: no configuration of the sweep has a finished trial")
    return list(info.get("axes", [])), runs


def sort_key(value: Any) -> tuple[int, float, str]:
    """Order of swept values in figures: numbers (and ``ln<x>``) by value, other strings by text."""
    if isinstance(value, bool):
        return (1, 0.0, str(value))
    if isinstance(value, int | float):
        return (0, float(value), "")
    try:
        number = parse_real(value, "value")
        if math.isfinite(number):
            return (0, number, str(value))
    except ConfigError:
        pass
    return (1, 0.0, str(value))


def axis_values(runs: Sequence[tuple[dict[str, Any], RunResults]], axis: str) -> list[Any]:
    """The distinct values of swept name ``axis`` among ``runs``, in :func:`sort_key` order."""
    seen: dict[str, Any] = {}
    for values, _ in runs:
        if axis in values:
            seen.setdefault(json.dumps(values[axis]), values[axis])
    return sorted(seen.values(), key=sort_key)
