"""The argument parser of ``ladips``: one function per sub-command, one-line errors.

The flags of ``run`` and ``reproduce`` that come from the learners and the tasks are derived
(:mod:`ladips.cli.flags`); a task or learner named by import path or entry point adds its own, found
by a look-ahead parse (:func:`parser_and_flags`).
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from .._validation import suggest
from ..experiments.config import DEFAULT_EVAL_SAMPLES
from ..experiments.registry import ALGORITHMS, TASKS, LearnerEntry, RegistryError, TaskEntry
from ..experiments.stats import STATISTICS
from ..learners.base import NONFINITE_CHOICES
from .flags import Flags, add_option_flags, add_param_flags

__all__ = ["COMMANDS", "Parser", "build_parser", "parser_and_flags"]

COMMANDS = ("run", "plot", "table", "reproduce", "render", "sweep")

RENAMED_OPTIONS = {"--physics": "--simulator"}
"""Options of earlier versions -> their new name (refused with a message naming the new one once
the old name is no flag of the parser)."""

_INVALID_CHOICE = re.compile(r"invalid choice: '([^']*)' \(choose from ([^)]*)\)")


def _renamed(unknown: Sequence[str]) -> str | None:
    """The message for the first option of an earlier version among ``unknown``, else None."""
    for word in unknown:
        old = word.split("=", 1)[0]
        if old in RENAMED_OPTIONS:
            return f"{old} was renamed {RENAMED_OPTIONS[old]}"
    return None


def _option_hint(unknown: Sequence[str], parser: argparse.ArgumentParser) -> str:
    """`` (did you mean --iterations?)`` for the mistyped options among ``unknown``, else ""."""
    valid = [s for action in parser._actions for s in action.option_strings if s.startswith("--")]
    hints = []
    for word in unknown:
        if word.startswith("--"):
            close = difflib.get_close_matches(word.split("=", 1)[0], valid, n=1, cutoff=0.6)
            hints += close
    return f" (did you mean {', '.join(dict.fromkeys(hints))}?)" if hints else ""


class _Lenient(Exception):
    """An error of the look-ahead parse (:func:`_named_classes`), which never exits."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``ladips run: error: ...``) and exit status 2; unknown options
    are reported by the sub-command they were given to, with the closest valid option suggested.
    ``lenient=True`` (the look-ahead parse) raises :class:`_Lenient` instead of exiting."""

    def __init__(self, *args: Any, lenient: bool = False, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.lenient = lenient
        self.commands: dict[str, argparse.ArgumentParser] = {}

    def parse_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> argparse.Namespace:
        parsed, unknown = self.parse_known_args(args, namespace)
        if unknown:
            parser = self.commands.get(getattr(parsed, "command", ""), self)
            renamed = _renamed(unknown)
            if renamed is not None:
                parser.error(renamed)
            parser.error(
                f"unrecognized arguments: {' '.join(unknown)}{_option_hint(unknown, parser)}"
            )
        return parsed

    def error(self, message: str) -> NoReturn:
        if self.lenient:
            raise _Lenient(message)
        choice = _INVALID_CHOICE.search(message)
        if choice is not None:
            valid = [c.strip().strip("'") for c in choice.group(2).split(",")]
            message = message.replace(
                choice.group(0), f"{choice.group(0)}{suggest(choice.group(1), valid)}"
            )
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# ---------------------------------------------------------------------------- argument types


def _int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    return value


def _positive(text: str) -> int:
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be ≥ 1, got {value}")
    return value


def _index(text: str) -> int:
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a trial index ≥ 0, got {value}")
    return value


# ---------------------------------------------------------------------------- shared groups


def _add_budget(p: argparse.ArgumentParser, *, full: bool) -> None:
    g = p.add_argument_group("budget (defaults: the paper's for the task)")
    if full:
        g.add_argument("--components", "-K", type=_int, help="K, number of sub-policies")
    g.add_argument("--trials", type=_int, help="independent trials")
    g.add_argument("--iterations", type=_int, help="updates per trial")
    g.add_argument("--samples", type=_int, help="new rollouts per iteration")
    if full:
        g.add_argument(
            "--max-samples",
            metavar="N|auto",
            help="sample reuse: samples per update incl. kept ones (0 = none; auto: sized from "
            "the batch and the model)",
        )
        g.add_argument(
            "--eval-samples",
            type=_int,
            default=DEFAULT_EVAL_SAMPLES,
            help="evaluation rollouts per sub-policy and iteration "
            f"(default {DEFAULT_EVAL_SAMPLES})",
        )
        g.add_argument(
            "--eval-every",
            type=_positive,
            metavar="N",
            help="evaluate the policy every N iterations and after the last (default 1; svsl: "
            "250 of its thousands of iterations)",
        )
    g.add_argument("--seed", type=_int, default=0, help="experiment seed (default 0)")


def _add_execution(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("execution")
    g.add_argument(
        "--workers",
        type=_int,
        default=0,
        help="parallel trial processes (0 = all cores, 1 = in this process; with "
        "--rollout-workers R: all cores / R)",
    )
    g.add_argument(
        "--rollout-workers",
        type=_positive,
        metavar="N",
        help="processes (--backend ray: Ray actors) that evaluate each batch of a trial's "
        "rollouts; the results are the same (default 1: the trial's own process)",
    )
    g.add_argument(
        "--tensorboard",
        action="store_true",
        help="write each trial's per-iteration metrics as TensorBoard event files into "
        "OUT/tensorboard/ while it runs (tensorboard --logdir runs/; pip install "
        "'ladips[tensorboard]')",
    )
    g.add_argument(
        "--restart",
        action="store_true",
        help="discard earlier trials in the output folder instead of resuming them",
    )
    g.add_argument(
        "--checkpoint-every",
        type=_positive,
        default=1,
        metavar="N",
        help="checkpoint every N iterations (default 1)",
    )
    g.add_argument("--no-progress", action="store_true", help="no progress bars")
    _add_backend(g)


def _add_backend(g: Any) -> None:
    from ..experiments.executor import executor_backends

    g.add_argument(
        "--backend",
        choices=executor_backends(),
        default="local",
        help="where the trials run: local processes (default) or a Ray cluster (ray; pip install "
        "'ladips[ray]')",
    )
    g.add_argument(
        "--address",
        metavar="HOST:PORT",
        help="--backend ray: the cluster's head node (ray start --head), or auto; default the "
        "running cluster Ray finds, else a local one with --workers CPUs",
    )


def _names(registry: Any) -> str:
    return ", ".join(registry.names())


# ---------------------------------------------------------------------------- the sub-commands


def _add_run(
    sub: Any,
    tasks: Sequence[TaskEntry],
    learners: Sequence[LearnerEntry],
    flags: Flags,
    lenient: bool,
) -> argparse.ArgumentParser:
    run = sub.add_parser(
        "run",
        help="run one experiment (resumes an unfinished one)",
        description="Run the trials of one experiment into --out (resumable).",
        lenient=lenient,
    )
    run.add_argument(
        "task",
        help=f"a task: {_names(TASKS)}, an installed entry point, or an import path "
        "package.module:Class",
    )
    run.add_argument(
        "--algo",
        default="ladips",
        help=f"learner: {_names(ALGORITHMS)}, an installed entry point, or an import path "
        "package.module:Class (default ladips)",
    )
    params = run.add_argument_group(
        "hyper-parameters (defaults: the learner's Params; a task may override them)"
    )
    options = run.add_argument_group("task options (defaults: the task's)")
    _add_budget(run, full=True)
    run.add_argument(
        "--nonfinite",
        choices=NONFINITE_CHOICES,
        default=NONFINITE_CHOICES[0],
        help="NaN or infinite rewards: stop the trial with an error (default) or drop the samples",
    )
    run.add_argument("--label", default="", help="name in legends and tables")
    run.add_argument("--out", type=Path, help="output folder (default runs/<task>_<algo>)")
    run.add_argument("--no-plot", action="store_true", help="do not write figures at the end")
    _add_execution(run)
    add_param_flags(params, run, learners, flags)
    add_option_flags(options, run, tasks, flags)
    return run


def _add_plot(sub: Any, lenient: bool) -> argparse.ArgumentParser:
    plot = sub.add_parser(
        "plot",
        help="figures of one or more run folders",
        description="Write the figures of run folders (curves overlaid).",
        lenient=lenient,
    )
    plot.add_argument(
        "folders", nargs="+", type=Path, metavar="DIR", help="run folders, or a sweep folder"
    )
    plot.add_argument(
        "--sweep",
        action="store_true",
        help="DIR are sweep folders (ladips sweep): final metrics against the swept values and "
        "the quality–diversity map (the default for a folder with sweep.json)",
    )
    plot.add_argument(
        "--out", type=Path, help="figure folder (default DIR/figures, or <common parent>/figures)"
    )
    plot.add_argument(
        "--statistic",
        choices=STATISTICS,
        default="mean",
        help="aggregate of the trials in the curves: mean, or interquartile mean (iqm; figures "
        "named <curve>_iqm) — robust to a few stalled trials (default mean)",
    )
    plot.add_argument(
        "--trial",
        type=_index,
        help="index of the trial whose final policy the trajectory figure shows "
        "(default: each run's first finished trial)",
    )
    return plot


def _add_table(sub: Any, lenient: bool) -> argparse.ArgumentParser:
    table = sub.add_parser(
        "table",
        help="results table of one or more run folders",
        description="Print the Markdown results table of run folders (as ladips reproduce "
        "writes it): final best sub-policy reward, the task's summary metrics, active "
        "sub-policies.",
        lenient=lenient,
    )
    table.add_argument("folders", nargs="+", type=Path, metavar="DIR", help="run folders")
    table.add_argument("--out", type=Path, help="also write the table to this file")
    return table


def _add_reproduce(sub: Any, flags: Flags, lenient: bool) -> argparse.ArgumentParser:
    from ..experiments.reproduce import paper_task, paper_tasks

    rep = sub.add_parser(
        "reproduce",
        help="run the paper's configurations, figures and table",
        description="Run the paper's configurations of a task, then write "
        "OUT/figures and OUT/results.md.",
        lenient=lenient,
    )
    rep.add_argument("task", choices=paper_tasks(), help="task")
    rep_options = rep.add_argument_group("task options (defaults: the task's)")
    _add_budget(rep, full=False)
    rep.add_argument("--out", type=Path, help="output folder (default runs/reproduce_<task>)")
    _add_execution(rep)
    add_option_flags(rep_options, rep, [TASKS[paper_task(name)] for name in paper_tasks()], flags)
    return rep


def _add_render(sub: Any, lenient: bool) -> argparse.ArgumentParser:
    render = sub.add_parser(
        "render",
        help="pictures and a video of a finished run's learned sub-policies (MuJoCo)",
        description="Render the final policy of one trial of a finished run folder: a picture per "
        "learned sub-policy and a GIF of them (the task must render, e.g. reaching; needs "
        "ladips[mujoco] and an offscreen GL backend, MUJOCO_GL=egl).",
        lenient=lenient,
    )
    render.add_argument("folder", type=Path, metavar="RUN_DIR", help="a finished run folder")
    render.add_argument("--out", type=Path, help="output folder (default RUN_DIR/render)")
    render.add_argument(
        "--trial", type=_index, help="trial index (default: the first finished trial)"
    )
    render.add_argument("--width", type=_positive, default=640, help="frame width (default 640)")
    render.add_argument("--height", type=_positive, default=480, help="frame height (default 480)")
    render.add_argument("--seed", type=_int, default=0, help="seed of the rollouts (default 0)")
    return render


def _add_sweep(sub: Any, lenient: bool) -> argparse.ArgumentParser:
    swp = sub.add_parser(
        "sweep",
        help="run a grid or list of configurations (a sweep file), then its figures",
        description="Run every configuration of a sweep file (JSON or TOML: a base configuration "
        "and a grid or list of values) into OUT/<name>/ (resumable: complete trials are skipped), "
        "then write OUT/figures (ladips plot OUT).",
        lenient=lenient,
    )
    swp.add_argument("spec", type=Path, metavar="FILE", help="sweep file (.json or .toml)")
    swp.add_argument(
        "--out", type=Path, help="output folder (default: the file's out, else runs/sweep_<FILE>)"
    )
    swp.add_argument("--no-plot", action="store_true", help="do not write figures at the end")
    _add_execution(swp)
    return swp


def _build(
    *,
    tasks: Sequence[TaskEntry] = (),
    learners: Sequence[LearnerEntry] = (),
    lenient: bool = False,
) -> tuple[Parser, Flags, Flags]:
    """The parser with the flags of the registered tasks and learners and of ``tasks`` and
    ``learners``; the derived flags of ``run`` and of ``reproduce``."""
    from ..experiments._version import package_version

    all_tasks = [*TASKS.values(), *(t for t in tasks if t.name not in TASKS)]
    all_learners = [*ALGORITHMS.values(), *(a for a in learners if a.name not in ALGORITHMS)]
    parser = Parser(
        prog="ladips", description="Layered Direct Policy Search experiments.", lenient=lenient
    )
    parser.add_argument("--version", action="version", version=f"ladips {package_version()}")
    sub = parser.add_subparsers(
        dest="command", required=True, parser_class=Parser, metavar="{" + ",".join(COMMANDS) + "}"
    )
    run_flags, reproduce_flags = Flags(), Flags()
    parser.commands.update(
        run=_add_run(sub, all_tasks, all_learners, run_flags, lenient),
        plot=_add_plot(sub, lenient),
        table=_add_table(sub, lenient),
        reproduce=_add_reproduce(sub, reproduce_flags, lenient),
        render=_add_render(sub, lenient),
        sweep=_add_sweep(sub, lenient),
    )
    return parser, run_flags, reproduce_flags


def _named_classes(argv: Sequence[str]) -> tuple[list[TaskEntry], list[LearnerEntry]]:
    """The task and learner ``argv`` names, if they are not registered yet (import paths, entry
    points): a look-ahead parse that never exits, so that their flags can be added."""
    words = [w for w in argv if w not in ("-h", "--help", "--version")]
    if not words or words[0] not in ("run", "reproduce"):
        return [], []
    parser = _build(lenient=True)[0]
    try:
        args, _ = parser.parse_known_args(words)
    except _Lenient:
        return [], []
    tasks, learners = [], []
    with contextlib.suppress(RegistryError):
        tasks.append(TASKS.resolve(args.task))
    if getattr(args, "algo", None) is not None:
        with contextlib.suppress(RegistryError):
            learners.append(ALGORITHMS.resolve(args.algo))
    return tasks, learners


def parser_and_flags(argv: Sequence[str] | None) -> tuple[Parser, Flags, Flags]:
    """:func:`build_parser` and the derived flags of ``run`` and ``reproduce``."""
    tasks, learners = _named_classes(argv) if argv is not None else ([], [])
    return _build(tasks=tasks, learners=learners)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser of ``ladips`` (sub-commands ``run``, ``plot``, ``table``,
    ``reproduce``, ``render``, ``sweep``), with the flags of every registered learner and task —
    and, given the arguments ``argv``, of the task and learner they name by import path or entry
    point."""
    return parser_and_flags(argv)[0]
