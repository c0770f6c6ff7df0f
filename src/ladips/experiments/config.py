"""The configuration of an experiment: one frozen, validated, JSON-serialisable value.

An :class:`ExperimentConfig` names a task (with its options), an algorithm (with its hyper-parameters),
the budget (components K, iterations, rollouts per iteration, reuse, trials), the seed and the
evaluation size. Task and algorithm are strings that rebuild them from the JSON alone: a registered
name (``"reaching"``, ``"ladips"``), an installed entry point, or an import path
``"package.module:Class"`` (:mod:`ladips.experiments.registry`).

Where the defaults come from — one source each:

* hyper-parameters: the learner's ``Params`` dataclass (:func:`ladips.learners.params.param_specs`:
  default, range, help), overridden per task by the task's registration (the paper's table tennis
  values); a value is checked by the ``Params`` field alone (:meth:`ParamSpec.check
  <ladips.learners.params.ParamSpec.check>`), so a bad one is refused with the same message
  whether it comes from Python, JSON or the command line;
* budget: the task's registration (:data:`~ladips.experiments.registry.DEFAULT_BUDGET` for an import
  path), so ``ExperimentConfig(task="reaching", algorithm="ladips")`` *is* the paper's reaching
  setting; ``max_samples`` (an integer or ``"auto"``) is checked by
  :func:`~ladips.learners.base.check_max_samples`, the learners' own check;
* task options: the task's constructor signature (defaults; the values of a ``Literal`` annotation),
  the registration naming which keywords are options.

Checked when the object is created: types, budget ranges, names of task options and
hyper-parameters (an unknown name gets the closest valid one suggested), and every hyper-parameter
against its ``Params`` field. What needs the task or the policy — option values (the task's
constructor), α ≤ ln K (the learner's constructor) — is checked by
:func:`~ladips.experiments.factory.check_available`, which every run calls before any work starts.
A float hyper-parameter may be given as a number or as a string: ``"0.5"``, ``"ln9.9"``,
``"ln 9.9"``, ``"ln(9.9)"`` or ``"log(9.9)"`` (parsed explicitly, never evaluated).

>>> config = ExperimentConfig(task="reaching", algorithm="ladips", params={"alpha": "ln9.9"})
>>> config.components, config.samples, round(config.params["alpha"], 4)
(10, 500, 2.2925)
>>> ExperimentConfig.from_json(config.to_json()) == config
True
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any, Literal

from .._validation import suggest
from ..learners.base import NONFINITE_CHOICES, check_max_samples, chooses_contexts
from .labels import alpha_text
from .registry import (
    ALGORITHMS,
    BUDGET_FIELDS,
    TASKS,
    E,
    LearnerEntry,
    Registry,
    RegistryError,
    TaskEntry,
)

__all__ = [
    "ALGORITHMS",
    "DEFAULT_EVAL_SAMPLES",
    "TASKS",
    "Budget",
    "ConfigError",
    "ExperimentConfig",
    "config_changes",
    "parse_alpha",
    "parse_real",
]

_FORMAT = "ladips.ExperimentConfig/1"

_NOT_HASHED = ("trials", "workers", "rollout_workers", "label")
"""Fields that change neither any trial's numbers nor which seed a trial gets."""

_HASHED_UNLESS_DEFAULT = {"eval_every": 1}
"""Fields added after results existed: hashed only when they differ from the default that
reproduces the earlier results, so that those results keep their trial hashes."""


class ConfigError(ValueError):
    """A configuration value is invalid (the message names the field and the problem)."""


_BUDGET_MIN = {"components": 1, "iterations": 1, "samples": 2, "trials": 1}

DEFAULT_EVAL_SAMPLES = 10
"""Evaluation rollouts per sub-policy and iteration unless a configuration says otherwise."""


# ---------------------------------------------------------------------------- helpers


_ALPHA = re.compile(r"^\s*(?:ln|log)\s*(?:\(\s*([^()]+?)\s*\)|\s*([^()\s]+))\s*$", re.IGNORECASE)


def parse_real(value: object, name: str = "alpha") -> float:
    """A float from a number or a string ``"0.5"``, ``"ln9.9"``, ``"ln 9.9"``, ``"ln(9.9)"``,
    ``"log(3)"`` (natural logarithm; the string is parsed, never evaluated); ``name`` is the
    parameter named in the error.

    >>> round(parse_real("ln(9.9)"), 6), parse_real("ln1"), parse_real(0.25)
    (2.292535, 0.0, 0.25)
    """
    if isinstance(value, bool):
        raise ConfigError(f"{name} must be a number or 'ln<x>', got {value!r}")
    if isinstance(value, int | float):
        return float(value)
    if not isinstance(value, str):
        raise ConfigError(f"{name} must be a number or 'ln<x>', got {type(value).__name__}")
    match = _ALPHA.match(value)
    try:
        if match is None:
            return float(value)
        arg = float(match.group(1) or match.group(2))
    except ValueError:
        raise ConfigError(
            f"{name}: cannot parse {value!r}; use a number or 'ln<x>' such as 'ln9.9'"
        ) from None
    if not arg > 0 or not math.isfinite(arg):
        raise ConfigError(f"{name}: the argument of ln must be a positive number, got {value!r}")
    return math.log(arg)


def parse_alpha(value: object) -> float:
    """α from a number or ``"ln<x>"`` (:func:`parse_real` for the parameter ``alpha``)."""
    return parse_real(value, "alpha")


def _check_int(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{name} must be ≥ {minimum}, got {value}")
    return int(value)


def _check_option(value: object, name: str, default: object) -> object:
    """A task option of the same JSON type as its default (an int option also takes an integral
    float, a float option an int); the task's constructor checks the value itself."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        if isinstance(value, float) and not value.is_integer():
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        return int(value)
    if isinstance(default, float):
        return parse_real(value, name)
    if not isinstance(value, str):
        raise ConfigError(f"{name} must be a string, got {value!r}")
    return value


def _resolve(registry: Registry[E], name: object, field_name: str) -> E:
    if not isinstance(name, str):
        raise ConfigError(f"{field_name} must be a string, got {name!r}")
    try:
        return registry.resolve(name)
    except RegistryError as err:
        raise ConfigError(f"{field_name}: {err}") from None


def _check_params(
    algorithm: str, entry: LearnerEntry, task: TaskEntry, given: Mapping[str, Any]
) -> dict[str, Any]:
    """Every hyper-parameter of the learner: its ``Params`` default, the task's override, the given
    value — each checked by its ``Params`` field (one place, one message)."""
    try:
        specs = entry.param_specs()
    except RegistryError as err:
        raise ConfigError(f"algorithm: {err}") from None
    values: dict[str, Any] = {name: spec.default for name, spec in specs.items()}
    overrides = task.params.get(algorithm, {})
    values.update({k: v for k, v in overrides.items() if k in specs})
    for key, value in given.items():
        if key not in specs:
            raise ConfigError(
                f"params: {algorithm} has no hyper-parameter {key!r}{suggest(key, specs)}"
            )
        values[key] = parse_real(value, key) if isinstance(value, str) else value
    checked = {}
    for name, value in values.items():
        try:
            checked[name] = specs[name].check(value)
        except ValueError as err:
            raise ConfigError(str(err)) from None
    try:  # the Params dataclass may check more (e.g. between its fields)
        entry.load().Params(**checked)
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from None
    return checked


def _check_mapping(value: object, name: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ConfigError(f"{name} must be a mapping of names to values, got {value!r}")
    for key in value:
        if not isinstance(key, str):
            raise ConfigError(f"{name}: keys must be strings, got {key!r}")
    return dict(value)


def _check_choice(value: object, name: str, valid: Sequence[str]) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{name} must be a string, got {value!r}")
    if value not in valid:
        raise ConfigError(f"{name}: unknown value {value!r}{suggest(value, valid)}")
    return value


def _check_options(name: str, task: TaskEntry, given: Mapping[str, Any]) -> dict[str, Any]:
    """Every option of the task: its constructor's default or the given value (of the default's
    type, one of its choices for a ``Literal`` option)."""
    try:
        defaults = task.default_options()
        choices = task.option_choices()
    except RegistryError as err:
        raise ConfigError(f"task: {err}") from None
    options = dict(defaults)
    for key, value in given.items():
        if key not in defaults:
            raise ConfigError(f"task_options: {name} has no option {key!r}{suggest(key, defaults)}")
        if key in choices:
            options[key] = _check_choice(value, key, choices[key])
        else:
            options[key] = _check_option(value, key, defaults[key])
    return options


def _schedule_length(
    config: ExperimentConfig, algo: LearnerEntry, params: Mapping[str, Any]
) -> int:
    """The iterations of a curriculum learner's schedule; a given ``iterations`` must equal it."""
    cls: Any = algo.load()
    length = int(cls.schedule_length(cls.Params(**params)))
    if config.iterations is not None and config.iterations != length:
        raise ConfigError(
            f"iterations: the trials of {config.algorithm} last its schedule of {length} "
            f"iterations (set by its hyper-parameters), got {config.iterations!r}; leave "
            "iterations unset"
        )
    return length


def _check_budget(
    config: ExperimentConfig, task: TaskEntry, algo: LearnerEntry, params: Mapping[str, Any]
) -> dict[str, Any]:
    """The budget fields of ``config``, unset ones from the task's registration (a flat learner:
    K = 1; a learner registered with ``components``: that K); ``max_samples`` by
    :func:`~ladips.learners.base.check_max_samples`. A curriculum learner
    (:func:`~ladips.learners.base.chooses_contexts`): ``iterations`` is the length of its
    schedule, ``max_samples`` 0 (it keeps its own samples)."""
    budget: dict[str, Any] = {}
    curriculum = chooses_contexts(algo.load())
    for name, default in task.default_budget().items():
        value = getattr(config, name)
        if name == "components" and algo.flat:
            default = 1
            if value not in (None, 1):
                raise ConfigError(
                    f"components must be 1 for the flat algorithm {config.algorithm}, got {value!r}"
                )
        if name == "components" and algo.components is not None:
            default = algo.components
        if name == "iterations" and curriculum:
            value = _schedule_length(config, algo, params)
        if name == "max_samples" and curriculum:
            if value not in (None, 0):
                raise ConfigError(
                    f"max_samples must be 0 for {config.algorithm}, which keeps its own samples "
                    f"(a learner that chooses its contexts), got {value!r}"
                )
            default = 0  # whatever the task's budget says for the other learners
        value = default if value is None else value
        if name == "max_samples":
            try:
                budget[name] = check_max_samples(value, budget["samples"])
            except ValueError as err:
                raise ConfigError(str(err)) from None
        else:
            budget[name] = _check_int(value, name, _BUDGET_MIN[name])
    return budget


@dataclass(frozen=True)
class Budget:
    """The resolved budget of a configuration (:attr:`ExperimentConfig.budget`)."""

    components: int
    iterations: int
    samples: int
    trials: int
    max_samples: int | Literal["auto"]


# ---------------------------------------------------------------------------- the config


@dataclass(frozen=True)
class ExperimentConfig:
    """An experiment: task, algorithm, budget, seed (immutable, validated on creation).

    Parameters
    ----------
    task : str
        A name of :data:`TASKS` ("reaching", "obstacle", "quadratic", "four-optima", …), an entry
        point of group ``ladips.tasks``, or an import path "package.module:Class".
    algorithm : str
        A name of :data:`ALGORITHMS` ("ladips", "hireps", "more", "creps", "svsl"), an entry point of
        group ``ladips.learners``, or an import path "package.module:Class".
    task_options : mapping, optional
        Task constructor options (reaching: ``tracking`` = "dynamics" | "ideal"; an import-path
        task: its constructor's keyword arguments).
    params : mapping, optional
        Hyper-parameters of the algorithm: the fields of its ``Params`` (ladips: xi, epsilon, h,
        alpha, …; hireps: epsilon, kappa; …). Unset ones take the task's override or the ``Params``
        default; the resolved mapping holds every field.
    components : int, optional
        K, sub-policies (flat algorithms: 1; SVSL: the components it starts with, default 1).
    iterations : int, optional
        Updates per trial. A learner that chooses its contexts (SVSL) runs its schedule: its
        iterations follow from its hyper-parameters (leave this unset).
    samples : int, optional
        New rollouts per iteration (the learning budget). Ignored by a learner that chooses its
        contexts, whose schedule fixes each iteration's rollouts (recorded as ``rollouts``).
    max_samples : int or "auto", optional
        Sample reuse: samples per update including kept ones; 0 = no reuse, else ≥ ``samples``;
        ``"auto"`` sizes the buffer from the batch and the model
        (:func:`~ladips.learners.base.auto_max_samples`). A string of digits is read as the
        integer (:func:`~ladips.learners.base.check_max_samples`).
    trials : int, optional
        Independent repetitions.
    seed : int
        Entropy of the experiment's :class:`numpy.random.SeedSequence`.
    eval_samples : int
        Evaluation rollouts per sub-policy and iteration (not counted in the learning budget).
    eval_every : int, optional
        Evaluate the policy after every this many iterations and after the last (1: every
        iteration); the evaluation metrics are NaN in the other rows (docs/experiments.md).
        Default: the learner's registration, 1 but for SVSL, whose 7,000–21,000 short iterations
        are evaluated every 250.
    nonfinite : {"raise", "drop"}
        What the learner does with NaN or infinite rewards of a task: stop the trial with an error
        naming the samples (default), or drop them (counted in the metric ``tell_dropped``).
    workers : int
        Parallel trials; 0 = all cores. Does not change any result.
    rollout_workers : int
        Processes (or Ray actors) that evaluate each batch of one trial, ≥ 1 (1 = in the trial's
        process; :class:`~ladips.experiments.rollouts.ParallelEvaluation`). Does not change any
        result.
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
    max_samples: int | Literal["auto"] | None = None
    trials: int | None = None
    seed: int = 0
    eval_samples: int = DEFAULT_EVAL_SAMPLES
    eval_every: int | None = None
    nonfinite: str = "raise"
    workers: int = 0
    rollout_workers: int = 1
    label: str = ""

    def __post_init__(self) -> None:
        task = _resolve(TASKS, self.task, "task")
        algo = _resolve(ALGORITHMS, self.algorithm, "algorithm")
        options = _check_options(self.task, task, _check_mapping(self.task_options, "task_options"))
        params = _check_params(self.algorithm, algo, task, _check_mapping(self.params, "params"))
        budget = _check_budget(self, task, algo, params)
        seed = _check_int(self.seed, "seed", 0)
        eval_samples = _check_int(self.eval_samples, "eval_samples", 1)
        eval_every = _check_int(
            algo.eval_every if self.eval_every is None else self.eval_every, "eval_every", 1
        )
        workers = _check_int(self.workers, "workers", 0)
        rollout_workers = _check_int(self.rollout_workers, "rollout_workers", 1)
        _check_choice(self.nonfinite, "nonfinite", NONFINITE_CHOICES)
        if not isinstance(self.label, str):
            raise ConfigError(f"label must be a string, got {self.label!r}")
        resolved = dict(
            task_options=MappingProxyType(options),
            params=MappingProxyType(params),
            seed=seed,
            eval_samples=eval_samples,
            eval_every=eval_every,
            workers=workers,
            rollout_workers=rollout_workers,
            **budget,
        )
        for name, value in resolved.items():
            object.__setattr__(self, name, value)

    @property
    def budget(self) -> Budget:
        """The resolved budget (plain integers, where the fields themselves may be unset)."""
        return Budget(**{name: getattr(self, name) for name in BUDGET_FIELDS})

    @property
    def task_entry(self) -> TaskEntry:
        """The registry entry of :attr:`task`."""
        return _resolve(TASKS, self.task, "task")

    @property
    def learner_entry(self) -> LearnerEntry:
        """The registry entry of :attr:`algorithm`."""
        return _resolve(ALGORITHMS, self.algorithm, "algorithm")

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # mappingproxy fields cannot be pickled: rebuild from the plain dict. The registry entries
        # travel along, so that a name registered at run time resolves in a spawned worker too.
        return (_restore, (self.to_dict(), self.task_entry, self.learner_entry))

    # ------------------------------------------------------------------ derived

    @property
    def display_label(self) -> str:
        """``label`` or a name derived from the algorithm and α (e.g. "LaDiPS α=ln 9.9")."""
        if self.label:
            return self.label
        name = self.learner_entry.display_name()
        # α is the gating's entropy bound of the mixture learners (SVSL's α is another weight)
        curriculum = chooses_contexts(self.learner_entry.load())
        if self.params.get("alpha") is not None and not curriculum:
            name += f" α={alpha_text(self.params['alpha'])}"
        return name

    def is_evaluated(self, done: int) -> bool:
        """Whether a trial evaluates its policy after its ``done``-th iteration: every
        ``eval_every``-th and the last."""
        period = self.eval_every or 1  # resolved on creation: never None
        return done % period == 0 or done == self.budget.iterations

    def replace(self, **changes: Any) -> ExperimentConfig:
        """A new configuration with some fields changed (validated again; the iterations of a
        learner that chooses its contexts follow its changed schedule, and ``eval_every`` a changed
        algorithm's default, unless given)."""
        data = self.to_dict()
        data.pop("format")
        unknown = [key for key in changes if key not in data]
        if unknown:
            raise ConfigError(
                f"unknown configuration field {unknown[0]!r}{suggest(unknown[0], data)}"
            )
        data.update(changes)
        if "iterations" not in changes and chooses_contexts(
            _resolve(ALGORITHMS, data["algorithm"], "algorithm").load()
        ):
            data["iterations"] = None  # derived again from the (changed) schedule
        if "algorithm" in changes and "eval_every" not in changes:
            data["eval_every"] = None  # the new learner's default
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

        ``trials``, ``workers``, ``rollout_workers`` and ``label`` are left out: they change neither
        any trial's results nor which seed a trial gets, so a run may be extended with more trials
        or resumed on another machine. ``eval_every`` counts only when it is not 1, the behaviour of
        the results written before it existed (their hashes stay valid).
        """
        data = self.to_dict()
        for name in _NOT_HASHED:
            data.pop(name)
        for name, default in _HASHED_UNLESS_DEFAULT.items():
            if data[name] == default:
                data.pop(name)
        text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _restore(data: dict[str, Any], task: TaskEntry, learner: LearnerEntry) -> ExperimentConfig:
    """Unpickle a configuration: adopt its registry entries if their names are unknown here."""
    TASKS.adopt(task)
    ALGORITHMS.adopt(learner)
    return ExperimentConfig.from_dict(data)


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
    before = {**_HASHED_UNLESS_DEFAULT, **before}  # a field added later: its earlier behaviour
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
