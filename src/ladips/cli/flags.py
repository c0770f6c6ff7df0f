"""The derived flags of ``ladips run`` and ``ladips reproduce`` and the configuration they give.

One flag per hyper-parameter of the learners (from their ``Params``: default, range and help; a
learner named by import path or entry point adds its own) and one per option of the tasks
(``--tracking``, ``--dim-theta``, …: default and choices from the task's constructor signature).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ..experiments.config import ConfigError, ExperimentConfig
from ..experiments.registry import ALGORITHMS, TASKS, LearnerEntry, RegistryError, TaskEntry

__all__ = [
    "Flags",
    "UsageError",
    "add_option_flags",
    "add_param_flags",
    "config_from_args",
    "task_options",
]


class UsageError(Exception):
    """A bad argument: reported as one line, exit status 2."""


@dataclass
class Flags:
    """The derived flags of one parser: hyper-parameter name -> option string, task option name ->
    option string (argparse dest ``param_<name>`` / ``option_<name>``)."""

    params: dict[str, str] = field(default_factory=dict)
    options: dict[str, str] = field(default_factory=dict)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _show_default(value: object) -> str:
    if value is None:
        return "set by the learner from the policy"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _taken(parser: argparse.ArgumentParser) -> set[str]:
    return {s for action in parser._actions for s in action.option_strings}


def _param_owners(learners: Sequence[LearnerEntry]) -> dict[str, list[tuple[str, Any]]]:
    """Hyper-parameter name -> [(learner name, its ParamSpec)] in first-seen order."""
    specs: dict[str, list[tuple[str, Any]]] = {}
    for entry in learners:
        try:
            for name, spec in entry.param_specs().items():
                specs.setdefault(name, []).append((entry.name, spec))
        except RegistryError:
            continue  # a learner without Params: refused by the configuration with the message
    return specs


def _param_help(name: str, owners: list[tuple[str, Any]]) -> str:
    """Each learner's own help text of hyper-parameter ``name``, with its default and range:
    ``<help> [ladips, more: default 1, in (0, inf)]; <other help> [hireps: …]``."""
    texts: dict[str, dict[str, list[str]]] = {}  # help -> default and range -> learners
    for algo, spec in owners:
        if spec.default is None:
            shown = f"default from the policy, else in {spec.range}"
        else:
            shown = f"default {_show_default(spec.default)}, in {spec.range}"
        texts.setdefault(spec.help or name, {}).setdefault(shown, []).append(algo)
    parts = []
    for text, groups in texts.items():
        where = "; ".join(f"{', '.join(algos)}: {shown}" for shown, algos in groups.items())
        parts.append(f"{text} [{where}]")
    text = "; ".join(parts)
    if name == "alpha":
        text += "; a number or ln<x>, e.g. ln9.9"
    return text


def add_param_flags(
    group: Any, parser: argparse.ArgumentParser, learners: Sequence[LearnerEntry], flags: Flags
) -> None:
    """One flag per hyper-parameter of ``learners``, from their ``Params`` (help, default, range).

    A name whose flag another option already has gets ``--param-<name>``.
    """
    taken = _taken(parser)
    for name, owners in _param_owners(learners).items():
        flag = _flag(name)
        if flag in taken:
            flag = _flag(f"param_{name}")
        text = _param_help(name, owners)
        group.add_argument(flag, dest=f"param_{name}", metavar="X", help=text.replace("%", "%%"))
        flags.params[name] = flag


def add_option_flags(
    group: Any, parser: argparse.ArgumentParser, tasks: Sequence[TaskEntry], flags: Flags
) -> None:
    """One flag per constructor option of ``tasks`` (``--tracking``, ``--dim-theta``, …)."""
    owners: dict[str, list[tuple[TaskEntry, Any]]] = {}
    for entry in tasks:
        try:
            defaults = entry.default_options()
        except RegistryError:
            continue
        for name, default in defaults.items():
            owners.setdefault(name, []).append((entry, default))
    taken = _taken(parser)
    for name, users in owners.items():
        flag = _flag(name)
        if flag in taken:
            flag = _flag(f"option_{name}")
        parts = []
        for entry, default in users:
            choices = entry.option_choices().get(name)
            text = entry.help.get(name, "")
            text = f"{entry.name}: {text + ', ' if text else ''}"
            text += f"{' | '.join(choices)}, " if choices else ""
            parts.append(text + f"default {_show_default(default)}")
        group.add_argument(
            flag, dest=f"option_{name}", metavar="V", help="; ".join(parts).replace("%", "%%")
        )
        flags.options[name] = flag


def _params(args: argparse.Namespace, flags: Flags, specs: dict[str, Any]) -> dict[str, Any]:
    """The hyper-parameters given on the command line (a flag of another learner is refused)."""
    params = {}
    for name, flag in flags.params.items():
        value = getattr(args, f"param_{name}")
        if value is None:
            continue
        if name not in specs:
            valid = ", ".join(flags.params[p] for p in specs if p in flags.params)
            raise UsageError(f"{flag} does not apply to --algo {args.algo} (its flags: {valid})")
        params[name] = value
    return params


def config_from_args(args: argparse.Namespace, flags: Flags) -> ExperimentConfig:
    """The configuration of ``ladips run``'s arguments."""
    try:
        learner = ALGORITHMS.resolve(args.algo)
        task = TASKS.resolve(args.task)
        specs = learner.param_specs()
    except RegistryError as err:
        raise ConfigError(str(err)) from None
    return ExperimentConfig(
        task=args.task,
        algorithm=args.algo,
        task_options=task_options(args, flags, task),
        params=_params(args, flags, specs),
        components=args.components,
        iterations=args.iterations,
        samples=args.samples,
        max_samples=args.max_samples,
        trials=args.trials,
        seed=args.seed,
        eval_samples=args.eval_samples,
        eval_every=args.eval_every,
        workers=args.workers,
        rollout_workers=args.rollout_workers or 1,
        nonfinite=args.nonfinite,
        label=args.label,
    )


_TRUE, _FALSE = ("true", "yes", "1", "on"), ("false", "no", "0", "off")


def _option_value(text: str, default: object, flag: str) -> object:
    """A task option's command-line text as the type of its default."""
    try:
        if isinstance(default, bool):
            if text.lower() not in _TRUE + _FALSE:
                raise ValueError
            return text.lower() in _TRUE
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return text  # parsed by the configuration (numbers and ln<x>)
    except ValueError:
        kind = "true or false" if isinstance(default, bool) else "an integer"
        raise UsageError(f"{flag}: expected {kind}, got {text!r}") from None
    return text


def task_options(args: argparse.Namespace, flags: Flags, task: TaskEntry) -> dict[str, Any]:
    """The task options given on the command line (a flag of another task is refused)."""
    defaults = task.default_options()
    options = {}
    for name, flag in flags.options.items():
        value = getattr(args, f"option_{name}", None)
        if value is None:
            continue
        if name not in defaults:
            valid = ", ".join(flags.options[o] for o in defaults if o in flags.options) or "none"
            raise UsageError(f"{flag} does not apply to task {args.task} (its options: {valid})")
        options[name] = _option_value(value, defaults[name], flag)
    return options
