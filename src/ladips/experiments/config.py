"""The configuration of an experiment: one frozen, validated, JSON-serialisable value.

An :class:`ExperimentConfig` names a task (with its options), an algorithm (with its hyper-parameters),
the budget (components K, iterations, rollouts per iteration, reuse, trials), the seed and the
evaluation size. Every field left unset takes the paper's value for that task and algorithm (SPEC §2.5,
§5), so ``ExperimentConfig(task="reaching", algorithm="ladips")`` *is* the paper's reaching setting.

Everything is checked when the object is created — types, ranges, α ≤ ln K, names of task options and
hyper-parameters (an unknown name gets the closest valid one suggested) — so that a bad value fails
before any work starts. ``alpha`` may be given as a number or as the strings ``"ln9.9"``, ``"ln 9.9"``,
``"ln(9.9)"`` or ``"log(9.9)"`` (parsed explicitly, never evaluated).

>>> config = ExperimentConfig(task="reaching", algorithm="ladips", params={"alpha": "ln9.9"})
>>> config.components, config.samples, round(config.params["alpha"], 4)
(10, 500, 2.2925)
>>> ExperimentConfig.from_json(config.to_json()) == config
True
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any

__all__ = [
    "ALGORITHMS",
    "TASKS",
    "AlgorithmSpec",
    "ConfigError",
    "ExperimentConfig",
    "TaskSpec",
    "config_changes",
    "parse_alpha",
    "suggest",
]

_FORMAT = "ladips.ExperimentConfig/1"

_NOT_HASHED = ("trials", "workers", "label")
"""Fields that change neither any trial's numbers nor which seed a trial gets."""


class ConfigError(ValueError):
    """A configuration value is invalid (the message names the field and the problem)."""


# ---------------------------------------------------------------------------- registries


@dataclass(frozen=True)
class TaskSpec:
    """A task the runner can build.

    Attributes
    ----------
    cls : str
        Class name in :mod:`ladips.tasks`.
    options : mapping
        Option name -> default value; options whose default is a str accept the values in ``choices``.
    choices : mapping
        Option name -> allowed values (for string options).
    budget : mapping
        The paper's components, iterations, samples, trials and max_samples for this task.
    params : mapping
        Algorithm name -> the paper's hyper-parameters for this task (overriding the algorithm's).
    """

    cls: str
    options: Mapping[str, Any]
    choices: Mapping[str, tuple[str, ...]]
    budget: Mapping[str, int]
    params: Mapping[str, Mapping[str, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class AlgorithmSpec:
    """A learner the runner can build: class name in :mod:`ladips`, hyper-parameter defaults, and
    whether it is flat (K = 1 only)."""

    cls: str
    label: str
    params: Mapping[str, float]
    flat: bool = False


_TOY_BUDGET = {"components": 4, "iterations": 30, "samples": 100, "trials": 5, "max_samples": 0}

TASKS: Mapping[str, TaskSpec] = MappingProxyType(
    {
        "reaching": TaskSpec(
            cls="PlanarReaching",
            options={"tracking": "dynamics"},
            choices={"tracking": ("dynamics", "ideal")},
            budget={
                "components": 10,
                "iterations": 100,
                "samples": 500,
                "trials": 20,
                "max_samples": 0,
            },
        ),
        "table-tennis": TaskSpec(
            cls="TableTennis",
            options={},
            choices={},
            budget={
                "components": 8,
                "iterations": 100,
                "samples": 50,
                "trials": 10,
                "max_samples": 1000,
            },
            params={
                "ladips": {"xi": 0.5, "epsilon": 0.01, "h": 3.0, "alpha": math.log(3.0)},
                "more": {"xi": 0.5, "h": 3.0},
            },
        ),
        "quadratic": TaskSpec(
            cls="ContextualQuadratic",
            options={"dim_theta": 5, "dim_context": 1},
            choices={},
            budget=_TOY_BUDGET,
        ),
        "four-optima": TaskSpec(
            cls="FourOptima",
            options={"dim_theta": 2, "dim_context": 1},
            choices={},
            budget=_TOY_BUDGET,
        ),
    }
)
"""Tasks by name (``ladips run NAME``)."""

ALGORITHMS: Mapping[str, AlgorithmSpec] = MappingProxyType(
    {
        "ladips": AlgorithmSpec(
            "LaDiPS",
            "LaDiPS",
            {"xi": 1.0, "epsilon": 0.5, "h": 2.0, "alpha": 0.0, "responsibility_power": 1.0},
        ),
        "more": AlgorithmSpec("ContextualMORE", "C-MORE", {"xi": 1.0, "h": 2.0}, flat=True),
        "hireps": AlgorithmSpec("HiREPS", "HiREPS", {"epsilon": 0.5, "kappa": 0.98}),
        "creps": AlgorithmSpec("CREPS", "C-REPS", {"epsilon": 0.5}, flat=True),
    }
)
"""Algorithms by name (``--algo NAME``) with the paper's hyper-parameters (SPEC §2.5, §3)."""

# name -> (lower bound, lower bound inclusive, upper bound or None)
_PARAM_RANGES: Mapping[str, tuple[float, bool, float | None]] = {
    "xi": (0.0, False, None),
    "epsilon": (0.0, False, None),
    "h": (0.0, False, None),
    "alpha": (0.0, True, None),  # upper bound ln K checked separately
    "responsibility_power": (0.0, True, None),
    "kappa": (0.0, False, 1.0),
}

_BUDGET_MIN = {"components": 1, "iterations": 1, "samples": 2, "trials": 1, "max_samples": 0}


# ---------------------------------------------------------------------------- helpers


def suggest(name: str, valid: list[str] | tuple[str, ...] | Mapping[str, Any]) -> str:
    """`` (did you mean 'x'?)`` for the closest valid name, or the list of valid names."""
    valid = sorted(valid)
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.5)
    if close:
        return f" (did you mean {close[0]!r}?)"
    return f" (valid: {', '.join(valid)})" if valid else " (none are accepted)"


_ALPHA = re.compile(r"^\s*(?:ln|log)\s*(?:\(\s*([^()]+?)\s*\)|\s*([^()\s]+))\s*$", re.IGNORECASE)


def parse_alpha(value: object) -> float:
    """α as a float from a number or a string ``"ln9.9"``, ``"ln 9.9"``, ``"ln(9.9)"``, ``"log(3)"``
    or ``"0.5"`` (natural logarithm; the string is parsed, never evaluated).

    >>> round(parse_alpha("ln(9.9)"), 6), parse_alpha("ln1"), parse_alpha(0.25)
    (2.292535, 0.0, 0.25)
    """
    if isinstance(value, bool):
        raise ConfigError(f"alpha must be a number or 'ln<x>', got {value!r}")
    if isinstance(value, int | float):
        return float(value)
    if not isinstance(value, str):
        raise ConfigError(f"alpha must be a number or 'ln<x>', got {type(value).__name__}")
    match = _ALPHA.match(value)
    try:
        if match is None:
            return float(value)
        arg = float(match.group(1) or match.group(2))
    except ValueError:
        raise ConfigError(
            f"alpha: cannot parse {value!r}; use a number or 'ln<x>' such as 'ln9.9'"
        ) from None
    if not arg > 0 or not math.isfinite(arg):
        raise ConfigError(f"alpha: the argument of ln must be a positive number, got {value!r}")
    return math.log(arg)


def _check_int(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{name} must be ≥ {minimum}, got {value}")
    return int(value)


def _check_real(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value}")
    low, inclusive, high = _PARAM_RANGES.get(name, (-math.inf, True, None))
    if value < low or (value == low and not inclusive) or (high is not None and value > high):
        left = "[" if inclusive else "("
        right = f"{high}]" if high is not None else "∞)"
        raise ConfigError(f"{name} must be in {left}{low:g}, {right}, got {value:g}")
    return value


def _check_mapping(value: object, name: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ConfigError(f"{name} must be a mapping of names to values, got {value!r}")
    for key in value:
        if not isinstance(key, str):
            raise ConfigError(f"{name}: keys must be strings, got {key!r}")
    return dict(value)


def _check_choice(value: object, name: str, valid: Mapping[str, Any]) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{name} must be a string, got {value!r}")
    if value not in valid:
        raise ConfigError(f"{name}: unknown value {value!r}{suggest(value, valid)}")
    return value


# ---------------------------------------------------------------------------- the config


@dataclass(frozen=True)
class ExperimentConfig:
    """An experiment: task, algorithm, budget, seed (immutable, validated on creation).

    Parameters
    ----------
    task : str
        A name of :data:`TASKS` ("reaching", "table-tennis", "quadratic", "four-optima").
    algorithm : str
        A name of :data:`ALGORITHMS` ("ladips", "hireps", "more", "creps").
    task_options : mapping, optional
        Task constructor options (reaching: ``tracking`` = "dynamics" | "ideal").
    params : mapping, optional
        Hyper-parameters of the algorithm (ladips: xi, epsilon, h, alpha, responsibility_power;
        hireps: epsilon, kappa; more: xi, h; creps: epsilon). Unset ones take the paper's values.
    components : int, optional
        K, sub-policies (flat algorithms: 1).
    iterations : int, optional
        Updates per trial.
    samples : int, optional
        New rollouts per iteration (the learning budget).
    max_samples : int, optional
        Sample reuse: samples per update including kept ones; 0 = no reuse, else ≥ ``samples``.
    trials : int, optional
        Independent repetitions.
    seed : int
        Entropy of the experiment's :class:`numpy.random.SeedSequence`.
    eval_samples : int
        Evaluation rollouts per sub-policy and iteration (not counted in the learning budget).
    nonfinite : {"raise", "drop"}
        What the learner does with NaN or infinite rewards of a task: stop the trial with an error
        naming the samples (default), or drop them (counted in the metric ``tell_dropped``).
    workers : int
        Parallel trials; 0 = all cores. Does not change any result.
    label : str
        Name in legends and tables; default derived from the algorithm and α.
    """

    task: str = "reaching"
    algorithm: str = "ladips"
    task_options: Mapping[str, Any] = field(default_factory=dict)
    params: Mapping[str, Any] = field(default_factory=dict)
    components: int | None = None
    iterations: int | None = None
    samples: int | None = None
    max_samples: int | None = None
    trials: int | None = None
    seed: int = 0
    eval_samples: int = 10
    nonfinite: str = "raise"
    workers: int = 0
    label: str = ""

    def __post_init__(self) -> None:
        task = TASKS[_check_choice(self.task, "task", TASKS)]
        algo = ALGORITHMS[_check_choice(self.algorithm, "algorithm", ALGORITHMS)]
        options = dict(task.options)
        for key, value in _check_mapping(self.task_options, "task_options").items():
            if key not in task.options:
                raise ConfigError(
                    f"task_options: {self.task} has no option {key!r}{suggest(key, task.options)}"
                )
            if key in task.choices:
                options[key] = _check_choice(value, key, dict.fromkeys(task.choices[key]))
            else:
                options[key] = _check_int(value, key, 1)
        params = dict(algo.params)
        params.update(task.params.get(self.algorithm, {}))
        for key, value in _check_mapping(self.params, "params").items():
            if key not in algo.params:
                raise ConfigError(
                    f"params: {self.algorithm} has no hyper-parameter {key!r}"
                    f"{suggest(key, algo.params)}"
                )
            params[key] = parse_alpha(value) if key == "alpha" else value
        params = {key: _check_real(value, key) for key, value in params.items()}
        budget = {}
        for name, default in task.budget.items():
            value = getattr(self, name)
            if name == "components" and algo.flat:
                default = 1
                if value not in (None, 1):
                    raise ConfigError(
                        f"components must be 1 for the flat algorithm "
                        f"{self.algorithm}, got {value!r}"
                    )
            budget[name] = _check_int(default if value is None else value, name, _BUDGET_MIN[name])
        if 0 < budget["max_samples"] < budget["samples"]:
            raise ConfigError(
                f"max_samples must be 0 (no reuse) or ≥ samples = {budget['samples']}, "
                f"got {budget['max_samples']}"
            )
        if "alpha" in params and params["alpha"] > math.log(budget["components"]) * (1 + 1e-12):
            raise ConfigError(
                f"alpha must be ≤ ln K = {math.log(budget['components']):.4g} for K = "
                f"{budget['components']}, got {params['alpha']:.4g}"
            )
        seed = _check_int(self.seed, "seed", 0)
        eval_samples = _check_int(self.eval_samples, "eval_samples", 1)
        workers = _check_int(self.workers, "workers", 0)
        _check_choice(self.nonfinite, "nonfinite", dict.fromkeys(("raise", "drop")))
        if not isinstance(self.label, str):
            raise ConfigError(f"label must be a string, got {self.label!r}")
        resolved = dict(
            task_options=MappingProxyType(options),
            params=MappingProxyType(params),
            seed=seed,
            eval_samples=eval_samples,
            workers=workers,
            **budget,
        )
        for name, value in resolved.items():
            object.__setattr__(self, name, value)

    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        # mappingproxy fields cannot be pickled; rebuild from the plain dict (for worker processes)
        return (ExperimentConfig.from_dict, (self.to_dict(),))

    # ------------------------------------------------------------------ derived

    @property
    def display_label(self) -> str:
        """``label`` or a name derived from the algorithm and α (e.g. "LaDiPS α=ln 9.9")."""
        if self.label:
            return self.label
        name = ALGORITHMS[self.algorithm].label
        if "alpha" in self.params:
            name += f" α=ln {math.exp(self.params['alpha']):.3g}"
        return name

    def replace(self, **changes: Any) -> ExperimentConfig:
        """A new configuration with some fields changed (validated again)."""
        data = self.to_dict()
        data.pop("format")
        unknown = [key for key in changes if key not in data]
        if unknown:
            raise ConfigError(
                f"unknown configuration field {unknown[0]!r}{suggest(unknown[0], data)}"
            )
        data.update(changes)
        return ExperimentConfig(**data)

    # ------------------------------------------------------------------ serialisation

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-compatible dict (every resolved value, plus a format tag)."""
        data: dict[str, Any] = {"format": _FORMAT}
        for f in fields(self):
            value = getattr(self, f.name)
            data[f.name] = dict(value) if isinstance(value, Mapping) else value
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ExperimentConfig:
        """Inverse of :meth:`to_dict`; an unknown key raises :class:`ConfigError` with a suggestion."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"configuration must be a mapping, got {type(data).__name__}")
        data = dict(data)
        fmt = data.pop("format", _FORMAT)
        if fmt != _FORMAT:
            raise ConfigError(f"format: expected {_FORMAT!r}, got {fmt!r}")
        names = [f.name for f in fields(cls)]
        for key in data:
            if key not in names:
                raise ConfigError(f"unknown configuration field {key!r}{suggest(key, names)}")
        return cls(**data)

    def to_json(self) -> str:
        """Indented JSON text (stable key order)."""
        return json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n"

    @classmethod
    def from_json(cls, text: str) -> ExperimentConfig:
        """Parse :meth:`to_json` output."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ConfigError(f"configuration is not valid JSON: {err}") from None
        return cls.from_dict(data)

    def trial_hash(self) -> str:
        """Stable hash of everything a trial's numbers depend on.

        ``trials``, ``workers`` and ``label`` are left out: they change neither any trial's results nor
        which seed a trial gets, so a run may be extended with more trials or resumed on another
        machine.
        """
        data = self.to_dict()
        for name in _NOT_HASHED:
            data.pop(name)
        text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, Mapping):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _show(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return "unset" if value is None else repr(value) if isinstance(value, str) else str(value)


def config_changes(old: Mapping[str, Any] | ExperimentConfig, new: ExperimentConfig) -> str:
    """The fields of the trial hash in which ``old`` and ``new`` differ, e.g. ``"samples: 50 -> 60,
    params.alpha: 0 -> 2.29253"`` (``old``: a configuration or its :meth:`~ExperimentConfig.to_dict`,
    perhaps of another ladips version); the two hashes if no field differs.

    >>> a = ExperimentConfig(task="quadratic", samples=50)
    >>> config_changes(a, a.replace(samples=60, params={"xi": 2.0}))
    'params.xi: 1 -> 2, samples: 50 -> 60'
    """
    before = _flatten(old.to_dict() if isinstance(old, ExperimentConfig) else old)
    after = _flatten(new.to_dict())
    changed = [
        f"{key}: {_show(before.get(key))} -> {_show(after.get(key))}"
        for key in sorted(set(before) | set(after))
        if key.split(".")[0] not in _NOT_HASHED and before.get(key) != after.get(key)
    ]
    if changed:
        return ", ".join(changed)
    try:
        old_config = old if isinstance(old, ExperimentConfig) else ExperimentConfig.from_dict(old)
        old_hash = old_config.trial_hash()
    except (ConfigError, TypeError):
        old_hash = "?"
    return f"hash {old_hash}, now {new.trial_hash()}"
