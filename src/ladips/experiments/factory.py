"""Build the task and the learner a configuration names, and check that they can be built.

Classes are looked up by name in :mod:`ladips.tasks` and :mod:`ladips` when needed, so that a learner
or task that is not part of this installation only fails for the configurations that use it — with a
clear message from :func:`check_available`, before any work starts.
"""

from __future__ import annotations

import inspect
from typing import Any

from .config import ALGORITHMS, TASKS, ConfigError, ExperimentConfig

__all__ = ["build_learner", "build_task", "check_available"]


def _task_class(config: ExperimentConfig) -> type:
    from .. import tasks

    name = TASKS[config.task].cls
    cls = getattr(tasks, name, None)
    if cls is None:
        raise ConfigError(f"task {config.task!r} is not available: ladips.tasks.{name} is missing")
    return cls


def _learner_class(config: ExperimentConfig) -> type:
    import ladips

    name = ALGORITHMS[config.algorithm].cls
    cls = getattr(ladips, name, None)
    if cls is None:
        raise ConfigError(
            f"algorithm {config.algorithm!r} is not available: ladips.{name} is missing"
        )
    return cls


def build_task(config: ExperimentConfig) -> Any:
    """The task object of ``config`` (``ladips.tasks.<cls>(**task_options)``)."""
    return _task_class(config)(**config.task_options)


def build_learner(config: ExperimentConfig, policy: Any) -> Any:
    """The learner of ``config`` on the initial ``policy``.

    ``max_samples`` and ``nonfinite`` are passed only when they differ from the defaults or the
    learner accepts them, so that a learner without these options still runs the default
    configurations.
    """
    cls = _learner_class(config)
    kwargs = dict(config.params)
    accepts = inspect.signature(cls).parameters
    if config.max_samples or "max_samples" in accepts:
        kwargs["max_samples"] = config.max_samples
    if config.nonfinite != "raise" or "nonfinite" in accepts:
        kwargs["nonfinite"] = config.nonfinite
    return cls(policy, **kwargs)


def check_available(config: ExperimentConfig) -> None:
    """Raise :class:`ConfigError` if the task or learner of ``config`` cannot be built here.

    Builds the task (cheap) and checks that the learner class exists and accepts the
    hyper-parameters.
    """
    try:
        build_task(config)
    except ConfigError:
        raise
    except (TypeError, ValueError) as err:
        raise ConfigError(f"task_options: {err}") from None
    cls = _learner_class(config)
    accepts = inspect.signature(cls).parameters
    wanted = list(config.params) + (["max_samples"] if config.max_samples else [])
    wanted += ["nonfinite"] if config.nonfinite != "raise" else []
    has_kwargs = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in accepts.values())
    for name in wanted:
        if name not in accepts and not has_kwargs:
            raise ConfigError(f"params: ladips.{cls.__name__} does not accept {name!r}")
