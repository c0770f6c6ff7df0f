"""Registries of the tasks and learners an experiment can name, with ``register()`` calls.

A configuration names its task and its learner by a string that rebuilds them from the JSON alone:

* a **registered name** — ``"reaching"``, ``"ladips"``, or one registered by a user's package with
  :func:`register_task` / :func:`register_learner` (Gymnasium / evosax style);
* an **entry point** of an installed package, looked up (and loaded) only when its name is used:
  group ``ladips.tasks`` for tasks, ``ladips.learners`` for learners. The entry point loads either
  the class itself (registered under the entry point's name with the default budget) or a function,
  called once without arguments, that makes its own ``register_*`` calls::

      [project.entry-points."ladips.tasks"]
      mytask = "mypkg.tasks:MyTask"

* an **import path** ``"package.module:Class"`` — no registration at all:
  ``ladips run mypkg.tasks:MyTask --algo mypkg:MyLearner``. Such a task gets :data:`DEFAULT_BUDGET`
  and its options from its constructor's keyword arguments; such a learner its label from the class
  name.

What an entry says (options, budget, per-task hyper-parameter overrides, the paper's configurations
for ``ladips reproduce``) is read by :class:`~ladips.experiments.config.ExperimentConfig`; the
learner's hyper-parameters themselves (defaults, ranges, help) come from its ``Params`` dataclass
(:func:`ladips.learners.params.param_specs`), never from here.

Worker processes (``--workers > 1`` starts them with ``spawn``) rebuild a configuration from its
pickle, which carries the registry entries it uses: a task registered at run time in the main
process also resolves in the workers, as long as its class can be pickled by reference (defined at
module level of an importable module).
"""

from __future__ import annotations

import importlib
import inspect
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from types import MappingProxyType
from typing import (
    TYPE_CHECKING,
    Any,
    ClassVar,
    Generic,
    Literal,
    TypeVar,
    cast,
    get_args,
    get_origin,
)

from .._validation import suggest
from ..learners.base import check_max_samples

if TYPE_CHECKING:
    from ..learners.base import Learner

__all__ = [
    "ALGORITHMS",
    "DEFAULT_BUDGET",
    "EXECUTORS",
    "TASKS",
    "ExecutorEntry",
    "LearnerEntry",
    "Registry",
    "TaskEntry",
    "import_object",
    "register_executor",
    "register_learner",
    "register_task",
]

DEFAULT_BUDGET: Mapping[str, int] = MappingProxyType(
    {"components": 4, "iterations": 30, "samples": 100, "trials": 5, "max_samples": 0}
)
"""The budget of a task that does not declare one (import paths, plain entry points)."""

BUDGET_FIELDS = ("components", "iterations", "samples", "trials", "max_samples")

INITIAL_POLICIES: Mapping[str, str] = MappingProxyType(
    {"mixture": "initial_policy", "local_experts": "initial_local_experts"}
)
"""The initial policies a learner may need (:attr:`LearnerEntry.policy`) -> the task's method."""

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
_OPTION_TYPES = (bool, int, float, str)


class RegistryError(ValueError):
    """A name that resolves to nothing, or a registration that is invalid."""


def import_object(path: str) -> Any:
    """The object of an import path ``"package.module:attribute"`` (attribute may be dotted).

    Raises
    ------
    RegistryError
        If the path is malformed, the module cannot be imported or has no such attribute.
    """
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise RegistryError(f"{path!r} is not an import path 'package.module:Class'")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as err:
        raise RegistryError(f"{path!r}: cannot import {module_name!r} ({err})") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise RegistryError(f"{path!r}: module {module_name!r} has no {attr!r}") from None
    return obj


def _class(cls: type | str, what: str) -> type:
    obj = import_object(cls) if isinstance(cls, str) else cls
    if not isinstance(obj, type):
        raise RegistryError(f"{what} must be a class, got {obj!r}")
    return obj


def _keywords(cls: type) -> dict[str, inspect.Parameter]:
    """The keyword parameters of ``cls``'s constructor, annotations evaluated where they can be."""
    try:
        signature = inspect.signature(cls, eval_str=True)
    except (NameError, SyntaxError):  # an annotation names what only a type checker sees
        signature = inspect.signature(cls)
    except (TypeError, ValueError):
        return {}
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return {name: p for name, p in signature.parameters.items() if p.kind in kinds}


def _constructor_options(cls: type) -> dict[str, Any]:
    """Keyword arguments of ``cls`` whose defaults are JSON scalars (bool, int, float, str)."""
    return {
        name: p.default
        for name, p in _keywords(cls).items()
        if isinstance(p.default, _OPTION_TYPES)
        and not (isinstance(p.default, float) and not math.isfinite(p.default))
    }


def _constructor_choices(cls: type) -> dict[str, tuple[str, ...]]:
    """Keyword arguments of ``cls`` annotated ``Literal["a", "b", …]`` (strings) -> the values."""
    choices = {}
    for name, p in _keywords(cls).items():
        if get_origin(p.annotation) is Literal:
            values = get_args(p.annotation)
            if all(isinstance(v, str) for v in values):
                choices[name] = values
    return choices


@dataclass(frozen=True)
class TaskEntry:
    """A task an experiment can name.

    Attributes
    ----------
    name : str
        Registered name, or the import path for an unregistered class.
    cls : type or str
        The class, or its import path (imported on first use).
    options : tuple of str, optional
        The constructor's keyword arguments that a configuration may set (``task_options``); None:
        every keyword argument with a bool, int, float or str default. Their defaults are the
        constructor's, and a keyword annotated ``Literal["a", "b"]`` takes those values only; the
        task's constructor checks the values.
    choices : mapping
        Option -> allowed values, for string options the signature does not annotate with
        ``Literal`` (checked with a suggestion on a typo).
    help : mapping
        Option -> help text of its command-line flag.
    budget : mapping
        Default components, iterations, samples, trials and max_samples (:data:`DEFAULT_BUDGET` for
        the ones left out).
    params : mapping
        Algorithm name -> hyper-parameter values that override the learner's ``Params`` defaults on
        this task (the paper's table tennis values).
    paper : tuple of (str, mapping)
        The paper's configurations of this task for ``ladips reproduce``: (folder name, configuration
        fields) each.
    paper_name : str
        The name of those configurations in ``ladips reproduce NAME`` (default: the task's name;
        the obstacle reacher's comparison is ``svsl-obstacle``).
    """

    WHAT: ClassVar[str] = "a class"

    name: str
    cls: type | str
    options: tuple[str, ...] | None = None
    choices: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    help: Mapping[str, str] = field(default_factory=dict)
    budget: Mapping[str, int | str] = field(default_factory=lambda: dict(DEFAULT_BUDGET))
    params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    paper: tuple[tuple[str, Mapping[str, Any]], ...] = ()
    paper_name: str = ""

    @staticmethod
    def accepts(obj: object) -> bool:
        """Whether ``obj`` can be the class of an entry."""
        return isinstance(obj, type)

    def load(self) -> type:
        """The task class."""
        return _class(self.cls, f"task {self.name!r}")

    def default_options(self) -> dict[str, Any]:
        """Option -> default value (the constructor's; see ``options``).

        Raises
        ------
        RegistryError
            If a named option is not a keyword argument of the constructor with a JSON scalar
            default.
        """
        defaults = _constructor_options(self.load())
        if self.options is None:
            return defaults
        missing = [name for name in self.options if name not in defaults]
        if missing:
            raise RegistryError(
                f"task {self.name!r}: options {missing} are not keyword arguments of the "
                "constructor with a bool, int, float or str default"
            )
        return {name: defaults[name] for name in self.options}

    def option_choices(self) -> dict[str, tuple[str, ...]]:
        """Option -> allowed values: the constructor's ``Literal`` annotations and ``choices``."""
        derived = _constructor_choices(self.load())
        options = self.default_options()
        return {k: v for k, v in {**derived, **self.choices}.items() if k in options}

    def default_budget(self) -> dict[str, int | Literal["auto"]]:
        """The budget fields of :data:`BUDGET_FIELDS`, the task's or the default ones."""
        budget: dict[str, int | Literal["auto"]] = {
            name: int(self.budget.get(name, DEFAULT_BUDGET[name]))
            for name in BUDGET_FIELDS
            if name != "max_samples"
        }
        budget["max_samples"] = check_max_samples(
            self.budget.get("max_samples", DEFAULT_BUDGET["max_samples"])
        )
        return budget


@dataclass(frozen=True)
class LearnerEntry:
    """A learner an experiment can name.

    Attributes
    ----------
    name : str
        Registered name, or the import path for an unregistered class.
    cls : type or str
        A :class:`ladips.Learner` subclass with a ``Params`` dataclass, or its import path.
    label : str
        Name in legends and tables (default: the class name).
    flat : bool
        The learner has one component only (its configurations default to, and require, K = 1).
    policy : {"mixture", "local_experts"}
        The initial policy the learner needs: the task's ``initial_policy(K, rng)`` (a
        :class:`~ladips.policy.GaussianMixturePolicy`, the learner built with ``max_samples`` and
        ``nonfinite``), or its ``initial_local_experts(K, rng)``
        (:class:`~ladips.tasks.protocol.ProvidesLocalExperts`: a
        :class:`~ladips.policy.local_experts.LocalExpertsPolicy`, the learner built with
        ``start=task.component_start`` and ``nonfinite``).
    components : int, optional
        The K its configurations default to (None: the task's; SVSL: 1, as its authors start).
    eval_every : int
        The ``eval_every`` its configurations default to (SVSL: 250 of its thousands of short
        iterations; 1: every iteration).
    """

    WHAT: ClassVar[str] = "a class"

    name: str
    cls: type | str
    label: str = ""
    flat: bool = False
    policy: str = "mixture"
    components: int | None = None
    eval_every: int = 1

    def __post_init__(self) -> None:
        if self.policy not in INITIAL_POLICIES:
            raise RegistryError(
                f"learner {self.name!r}: policy must be one of {tuple(INITIAL_POLICIES)}, "
                f"got {self.policy!r}"
            )

    @staticmethod
    def accepts(obj: object) -> bool:
        """Whether ``obj`` can be the class of an entry."""
        return isinstance(obj, type)

    def load(self) -> type[Learner]:
        """The learner class."""
        return cast("type[Learner]", _class(self.cls, f"learner {self.name!r}"))

    def display_name(self) -> str:
        """``label`` or the class name."""
        return self.label or self.load().__name__

    def param_specs(self) -> dict[str, Any]:
        """name -> :class:`~ladips.learners.params.ParamSpec` of the learner's ``Params``."""
        from ..learners.params import param_specs

        cls = self.load()
        try:
            return param_specs(cls)
        except ValueError:
            raise RegistryError(
                f"learner {self.name!r}: {cls.__qualname__} has no Params dataclass of "
                "hyper-parameters (see the README, 'Write a learner')"
            ) from None


@dataclass(frozen=True)
class ExecutorEntry:
    """An executor backend :func:`~ladips.experiments.executor.make_executor` can name.

    Attributes
    ----------
    name : str
        Registered name (``"local"``, ``"ray"``, …), or an import path.
    cls : callable or str
        A factory ``(workers, **options) -> Executor`` (an executor class or a function), or its
        import path (imported only when the backend is first used).
    """

    WHAT: ClassVar[str] = "callable"

    name: str
    cls: Callable[..., Any] | str

    @staticmethod
    def accepts(obj: object) -> bool:
        """Whether ``obj`` can be the factory of an entry."""
        return callable(obj)

    def load(self) -> Callable[..., Any]:
        """The factory."""
        obj = import_object(self.cls) if isinstance(self.cls, str) else self.cls
        if not callable(obj):
            raise RegistryError(f"executor {self.name!r} must be callable, got {obj!r}")
        return cast("Callable[..., Any]", obj)


E = TypeVar("E", TaskEntry, LearnerEntry, ExecutorEntry)


class Registry(Mapping[str, E], Generic[E]):
    """Name -> entry, filled by :meth:`register`, entry points and import paths.

    As a mapping it holds the registered names only (entry points appear once loaded);
    :meth:`resolve` also loads entry points and accepts import paths; :meth:`names` lists the
    registered and the installed entry-point names without importing anything.

    Parameters
    ----------
    kind : {"task", "learner"}
    group : str
        The entry-point group of installed packages.
    entry : type
        :class:`TaskEntry` or :class:`LearnerEntry`.
    """

    def __init__(self, kind: str, group: str, entry: type[E]) -> None:
        self.kind = kind
        self.group = group
        self._entry: type[E] = entry
        self._entries: dict[str, E] = {}

    # ------------------------------------------------------------------ the mapping

    def __getitem__(self, name: str) -> E:
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    # ------------------------------------------------------------------ registration

    def register(self, name: str, cls: Any, *, override: bool = False, **spec: Any) -> E:
        """Register ``cls`` (a class — an executor: a factory — or its import path) under ``name``.

        Parameters
        ----------
        name : str
            Letters, digits, ``_``, ``.``, ``-`` (no ``:``, which marks an import path).
        cls : type, callable or str
        override : bool
            Replace an existing registration of ``name`` (otherwise refused).
        **spec
            The other fields of the entry (:class:`TaskEntry` / :class:`LearnerEntry`).

        Returns
        -------
        entry : TaskEntry, LearnerEntry or ExecutorEntry
        """
        if not isinstance(name, str) or not _NAME.match(name):
            raise RegistryError(
                f"name must be letters, digits, '_', '.' or '-' (no ':'), got {name!r}"
            )
        if name in self._entries and not override:
            raise RegistryError(
                f"{self.kind} {name!r} is already registered (pass override=True to replace it)"
            )
        if not (isinstance(cls, str) or self._entry.accepts(cls)):
            raise RegistryError(f"cls must be {self._entry.WHAT} or an import path, got {cls!r}")
        try:
            entry = self._entry(name=name, cls=cls, **spec)
        except TypeError as err:
            raise RegistryError(f"register {self.kind} {name!r}: {err}") from None
        self._entries[name] = entry
        return entry

    def unregister(self, name: str) -> None:
        """Remove a registration (``KeyError`` if there is none)."""
        del self._entries[name]

    def adopt(self, entry: E) -> None:
        """Register ``entry`` unless its name already resolves (used when a configuration is
        unpickled in a worker process)."""
        if ":" not in entry.name and entry.name not in self._entries:
            self._entries[entry.name] = entry

    # ------------------------------------------------------------------ look-up

    def _entry_points(self) -> dict[str, metadata.EntryPoint]:
        return {ep.name: ep for ep in metadata.entry_points(group=self.group)}

    def names(self) -> list[str]:
        """The registered names and those of installed entry points, sorted."""
        return sorted(set(self._entries) | set(self._entry_points()))

    def resolve(self, name: str) -> E:
        """The entry of a registered name, an entry point's name, or an import path.

        Raises
        ------
        RegistryError
            If ``name`` is none of these (the message suggests the closest name).
        """
        if not isinstance(name, str):
            raise RegistryError(f"{self.kind} must be a string, got {name!r}")
        if name in self._entries:
            return self._entries[name]
        if ":" in name:
            obj = import_object(name)
            if not self._entry.accepts(obj):
                raise RegistryError(f"{self.kind} {name!r} must be {self._entry.WHAT}, got {obj!r}")
            return self._entry(name=name, cls=obj)
        point = self._entry_points().get(name)
        if point is not None:
            return self._load_entry_point(point)
        raise RegistryError(
            f"unknown {self.kind} {name!r}{suggest(name, self.names())}; or give an import path "
            "'package.module:Class'"
        )

    def _load_entry_point(self, point: metadata.EntryPoint) -> E:
        try:
            obj = point.load()
        except Exception as err:
            raise RegistryError(
                f"{self.kind} {point.name!r}: entry point {point.value!r} of group {self.group!r} "
                f"failed to load ({type(err).__name__}: {err})"
            ) from None
        if self._entry.accepts(obj):
            return self.register(point.name, obj, override=True)
        if callable(obj):
            obj()
            if point.name in self._entries:
                return self._entries[point.name]
        raise RegistryError(
            f"{self.kind} {point.name!r}: entry point {point.value!r} is neither a class nor a "
            f"function that registers {point.name!r}"
        )


TASKS: Registry[TaskEntry] = Registry("task", "ladips.tasks", TaskEntry)
"""The tasks by name (``ladips run NAME``)."""

ALGORITHMS: Registry[LearnerEntry] = Registry("learner", "ladips.learners", LearnerEntry)
"""The learners by name (``ladips run TASK --algo NAME``)."""

EXECUTORS: Registry[ExecutorEntry] = Registry("executor", "ladips.executors", ExecutorEntry)
"""The executor backends by name (``ladips run ... --backend NAME``); an installed package offers
one by an entry point of group ``ladips.executors`` whose value is the factory."""


def register_learner(
    name: str,
    cls: type | str,
    *,
    label: str = "",
    flat: bool = False,
    policy: str = "mixture",
    components: int | None = None,
    eval_every: int = 1,
    override: bool = False,
) -> LearnerEntry:
    """Register a learner class (a :class:`ladips.Learner` subclass with ``Params``, or a
    curriculum learner, :class:`~ladips.learners.base.CurriculumLearner`) under ``name``.

    ``label`` names it in legends and tables; ``flat=True`` for a single-component learner;
    ``policy`` the initial policy it needs, ``components`` its default K and ``eval_every`` its
    default evaluation period (:class:`LearnerEntry`).
    """
    return ALGORITHMS.register(
        name,
        cls,
        label=label,
        flat=flat,
        policy=policy,
        components=components,
        eval_every=eval_every,
        override=override,
    )


def register_executor(
    name: str, factory: Callable[..., Any] | str, *, override: bool = False
) -> ExecutorEntry:
    """Make ``make_executor(name, workers, **options)`` call ``factory(workers, **options)``.

    ``factory`` is an executor class or function, or its ``"module:attribute"`` path, imported only
    when the backend is first used (so that registering costs no import).
    """
    return EXECUTORS.register(name, factory, override=override)


def register_task(
    name: str,
    cls: type | str,
    *,
    options: Sequence[str] | None = None,
    choices: Mapping[str, Sequence[str]] | None = None,
    help: Mapping[str, str] | None = None,
    budget: Mapping[str, int | str] | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    paper: tuple[tuple[str, Mapping[str, Any]], ...] = (),
    paper_name: str = "",
    override: bool = False,
) -> TaskEntry:
    """Register a task class under ``name`` (see :class:`TaskEntry` for the fields).

    >>> from ladips.experiments import TASKS
    >>> TASKS["quadratic"].default_budget()["components"]
    4
    """
    unknown = set(budget or {}) - set(BUDGET_FIELDS)
    if unknown:
        raise RegistryError(f"budget: unknown fields {sorted(unknown)} (valid: {BUDGET_FIELDS})")
    return TASKS.register(
        name,
        cls,
        override=override,
        options=None if options is None else tuple(options),
        choices={k: tuple(v) for k, v in (choices or {}).items()},
        help=dict(help or {}),
        budget={**DEFAULT_BUDGET, **(budget or {})},
        params={k: dict(v) for k, v in (params or {}).items()},
        paper=tuple((folder, dict(f)) for folder, f in paper),
        paper_name=paper_name,
    )


# ---------------------------------------------------------------------------- the package's own


def _register_builtins() -> None:
    from .. import learners

    # by import path: an executor module is imported only when its backend is chosen
    register_executor("local", "ladips.experiments.executor:local_executor")
    register_executor("sequential", "ladips.experiments.executor:SequentialExecutor")
    register_executor("ray", "ladips.experiments.ray_executor:RayExecutor")

    register_learner("ladips", learners.LaDiPS, label="LaDiPS")
    register_learner("more", learners.ContextualMORE, label="C-MORE", flat=True)
    register_learner("hireps", learners.HiREPS, label="HiREPS")
    register_learner("creps", learners.CREPS, label="C-REPS", flat=True)
    register_learner(
        "svsl", learners.SVSL, label="SVSL", policy="local_experts", components=1, eval_every=250
    )

    _register_reaching()
    _register_toys()
    _register_table_tennis()
    _register_arrival_table_tennis()
    _register_obstacle()


def _register_reaching() -> None:
    from .. import tasks

    register_task(
        "reaching",
        tasks.PlanarReaching,
        options=("tracking", "simulator"),
        help={
            "tracking": "PD + feed-forward on the arm dynamics, or ideal tracking",
            "simulator": "the arm's simulator: the fast numba kernel or MuJoCo (the reference)",
        },
        budget={"components": 10, "iterations": 100, "samples": 500, "trials": 20},
        paper=(  # paper Fig. 2
            ("hireps", {"algorithm": "hireps", "label": "HiREPS"}),
            (
                "ladips_ln1",
                {"algorithm": "ladips", "params": {"alpha": 0.0}, "label": "LaDiPS α=ln 1"},
            ),
            (
                "ladips_ln9.9",
                {"algorithm": "ladips", "params": {"alpha": "ln9.9"}, "label": "LaDiPS α=ln 9.9"},
            ),
        ),
    )


def _register_toys() -> None:
    from .. import tasks

    toy_budget = {"components": 4, "iterations": 30, "samples": 100, "trials": 5}
    register_task(
        "quadratic",
        tasks.ContextualQuadratic,
        options=("dim_theta", "dim_context"),
        help={"dim_theta": "dθ", "dim_context": "dx"},
        budget=toy_budget,
    )
    register_task(
        "four-optima",
        tasks.FourOptima,
        options=("dim_theta", "dim_context"),
        help={"dim_theta": "dθ (≥ 2)", "dim_context": "dx"},
        budget=toy_budget,
    )


def _register_table_tennis() -> None:
    from .. import tasks

    # the paper's table tennis (docs/algorithms.md §10): registered once the task exists
    table_tennis = getattr(tasks, "TableTennis", None)
    if isinstance(table_tennis, type):
        register_task(
            "table-tennis",
            table_tennis,
            # its constructor's physical constants are not experiment options; the simulator is
            options=("simulator",),
            help={"simulator": "the simulator: the fast ball model or MuJoCo (the reference)"},
            budget={**TABLE_TENNIS_BUDGET, "trials": 10},
            params=TABLE_TENNIS_PARAMS,
            paper=(
                ("hireps", {"algorithm": "hireps", "label": "HiREPS"}),
                ("ladips", {"algorithm": "ladips", "label": "LaDiPS α=ln 3"}),
            ),
        )


TABLE_TENNIS_BUDGET = {"components": 8, "iterations": 100, "samples": 50, "max_samples": 1000}
"""The paper's table tennis budget (paper IV-C): 100 iterations of 50 new rollouts, 1000 kept."""
TABLE_TENNIS_PARAMS = {
    "ladips": {"xi": 0.5, "epsilon": 0.01, "h": 3.0, "alpha": math.log(3.0)},
    "more": {"xi": 0.5, "h": 3.0},
}
"""The paper's table tennis hyper-parameters (docs/algorithms.md §10)."""


def _register_arrival_table_tennis() -> None:
    from .. import tasks

    # SVSL on table tennis (docs/results.md, docs/design-notes.md "SVSL on table tennis"): the
    # context is the arrival offset u ∈ [−1, 1], a box SVSL can choose its contexts in; a
    # component's stroke is its index mod 2, so no component is removed at the end
    # (remove_threshold = 0); 8 components × 100 iterations (53,312 rollouts); β = 0.2 as on the
    # obstacle reacher and expert steps of KL 0.05 instead of the authors' 0.01 (final average
    # reward of `ladips run table-tennis-arrival --algo svsl --trials 3`: β = 1 and ε_θ = 0.01
    # −0.389, β = 0.2 and 0.01 −0.164, 0.05 −0.044, 0.1 −0.052; docs/design-notes.md)
    svsl = {
        "n_additions": 7,
        "iterations_per_component": 100,
        "weight_iterations": 50,
        "remove_threshold": 0.0,
        "beta": 0.2,
        "expert_kl": 0.05,
    }
    large = {"samples": 500}  # 100 iterations × 500 new rollouts: SVSL's budget (50k)
    register_task(
        "table-tennis-arrival",
        tasks.ArrivalTableTennis,
        options=("simulator",),
        help={"simulator": "the simulator: the fast ball model or MuJoCo (the reference)"},
        budget={**TABLE_TENNIS_BUDGET, "trials": 5},  # 5 trials, as svsl-obstacle
        params={**TABLE_TENNIS_PARAMS, "svsl": svsl},
        paper_name="svsl-table-tennis",
        paper=(
            ("svsl", {"algorithm": "svsl", "params": svsl, "label": "SVSL", "eval_every": 50}),
            ("ladips", {"algorithm": "ladips", "label": "LaDiPS α=ln 3, 100 × 500", **large}),
            ("hireps", {"algorithm": "hireps", "label": "HiREPS, 100 × 500", **large}),
            ("ladips-paper", {"algorithm": "ladips", "label": "LaDiPS α=ln 3, 100 × 50"}),
            ("hireps-paper", {"algorithm": "hireps", "label": "HiREPS, 100 × 50"}),
        ),
    )


def _register_obstacle() -> None:
    from .. import tasks

    # issue 17's comparison on SVSL's obstacle reacher (docs/results.md): ≈ 775k rollouts each
    evaluated = {"eval_every": 50}  # the test performance (1,000 targets) of 31 iterations
    # SVSL on this task: 27 additions × 250 iterations (the authors' code's default phase length;
    # 769,748 rollouts), the least covered start (start_candidates = 1000, the default) and a
    # context entropy bonus β = 0.2 instead of the authors' 1 (docs/design-notes.md, "SVSL: the
    # context entropy bonus β")
    svsl = {"n_additions": 27, "iterations_per_component": 250, "beta": 0.2}
    register_task(
        "obstacle",
        tasks.PlanarObstacle,
        options=(),
        budget={"components": 10, "iterations": 1550, "samples": 500, "trials": 5},
        params={"svsl": svsl},
        paper_name="svsl-obstacle",
        paper=(
            ("svsl", {"algorithm": "svsl", "params": svsl, "label": "SVSL"}),
            (  # the authors' settings, random starts, 20 of their 60 additions: ≈ 755k rollouts
                "svsl-authors",
                {
                    "algorithm": "svsl",
                    "params": {
                        "n_additions": 20,
                        "iterations_per_component": 350,
                        "beta": 1.0,
                        "start_candidates": 0,
                    },
                    "label": "SVSL (authors' settings)",
                },
            ),
            (  # the best of a sweep (issue 17)
                "ladips",
                {
                    "algorithm": "ladips",
                    "params": {"alpha": 0.5 * math.log(10.0), "xi": 0.3, "h": 0.5},
                    "label": "LaDiPS α=½ ln 10",
                    **evaluated,
                },
            ),
            ("hireps", {"algorithm": "hireps", "label": "HiREPS", **evaluated}),
            (
                "more",
                {"algorithm": "more", "params": {"xi": 0.1}, "label": "C-MORE", **evaluated},
            ),
        ),
    )


_register_builtins()
