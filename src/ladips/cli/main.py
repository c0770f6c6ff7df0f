"""The ``ladips`` command line: ``run``, ``plot`` and ``reproduce``.

::

    ladips run reaching --algo ladips --alpha ln9.9 --trials 20 --out runs/ladips_ln9.9
    ladips plot runs/hireps runs/ladips_ln9.9 --out figures
    ladips reproduce reaching --out runs/paper

Exit status: 0 on success, 1 if a trial failed (its folder's ``status.json`` holds the traceback) or
a file could not be read or written (one line on stderr), 2 for a bad argument or configuration (one
line on stderr, no traceback; a mistyped option gets the closest one suggested), 130 on Ctrl-C and
143 on SIGTERM (the trials are marked interrupted; rerun the same command to resume).
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import re
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from ..experiments.config import ALGORITHMS, TASKS, ConfigError, ExperimentConfig, suggest
from ..experiments.stats import STATISTICS

__all__ = ["build_parser", "main"]

_PARAM_FLAGS = {
    "xi": ("--xi", float, "ξ, KL bound of each sub-policy update (ladips, more)"),
    "epsilon": (
        "--epsilon",
        float,
        "ε, KL bound of the gating (ladips) or of the reweighting (hireps, creps)",
    ),
    "h": ("--h", float, "h, largest entropy drop of a sub-policy per update (ladips, more)"),
    "alpha": (
        "--alpha",
        str,
        "α, lower bound on the gating entropy (ladips): a number or ln<x>, "
        "e.g. ln9.9; at most ln K",
    ),
    "kappa": (
        "--kappa",
        float,
        "κ, entropy bound as a fraction of the old responsibilities' entropy (hireps)",
    ),
    "responsibility_power": (
        "--responsibility-power",
        float,
        "p, power of the responsibilities in the sub-policy weights (ladips)",
    ),
}


class UsageError(Exception):
    """A bad argument: reported as one line, exit status 2."""


_INVALID_CHOICE = re.compile(r"invalid choice: '([^']*)' \(choose from ([^)]*)\)")


def _option_hint(unknown: Sequence[str], parser: argparse.ArgumentParser) -> str:
    """`` (did you mean --iterations?)`` for the mistyped options among ``unknown``, else ""."""
    valid = [s for action in parser._actions for s in action.option_strings if s.startswith("--")]
    hints = []
    for word in unknown:
        if word.startswith("--"):
            close = difflib.get_close_matches(word.split("=", 1)[0], valid, n=1, cutoff=0.6)
            hints += close
    return f" (did you mean {', '.join(dict.fromkeys(hints))}?)" if hints else ""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``ladips run: error: ...``) and exit status 2; unknown options
    are reported by the sub-command they were given to, with the closest valid option suggested."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)
        self.commands: dict[str, argparse.ArgumentParser] = {}

    def parse_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> argparse.Namespace:
        parsed, unknown = self.parse_known_args(args, namespace)
        if unknown:
            parser = self.commands.get(getattr(parsed, "command", None), self)
            parser.error(
                f"unrecognized arguments: {' '.join(unknown)}{_option_hint(unknown, parser)}"
            )
        return parsed

    def error(self, message: str) -> NoReturn:
        choice = _INVALID_CHOICE.search(message)
        if choice is not None:
            valid = [c.strip().strip("'") for c in choice.group(2).split(",")]
            message = message.replace(
                choice.group(0), f"{choice.group(0)}{suggest(choice.group(1), valid)}"
            )
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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
            type=_int,
            help="sample reuse: samples per update incl. kept ones (0 = none)",
        )
        g.add_argument(
            "--eval-samples",
            type=_int,
            default=10,
            help="evaluation rollouts per sub-policy and iteration (default 10)",
        )
    g.add_argument("--seed", type=_int, default=0, help="experiment seed (default 0)")
    g.add_argument(
        "--tracking",
        choices=TASKS["reaching"].choices["tracking"],
        help="reaching: PD + feed-forward on the arm dynamics (default) or ideal tracking",
    )


def _add_execution(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("execution")
    g.add_argument(
        "--workers",
        type=_int,
        default=0,
        help="parallel trial processes (0 = all cores, 1 = in this process)",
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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ladips`` (sub-commands ``run``, ``plot``, ``reproduce``)."""
    from .. import __version__

    parser = _Parser(prog="ladips", description="Layered Direct Policy Search experiments.")
    parser.add_argument("--version", action="version", version=f"ladips {__version__}")
    sub = parser.add_subparsers(
        dest="command", required=True, parser_class=_Parser, metavar="{run,plot,reproduce}"
    )

    run = sub.add_parser(
        "run",
        help="run one experiment (resumes an unfinished one)",
        description="Run the trials of one experiment into --out (resumable).",
    )
    run.add_argument("task", choices=sorted(TASKS), help="task")
    run.add_argument(
        "--algo", choices=sorted(ALGORITHMS), default="ladips", help="learner (default ladips)"
    )
    g = run.add_argument_group("hyper-parameters (defaults: the paper's)")
    for name, (flag, kind, text) in _PARAM_FLAGS.items():
        g.add_argument(flag, dest=name, type=kind, help=text)
    _add_budget(run, full=True)
    run.add_argument(
        "--nonfinite",
        choices=("raise", "drop"),
        default="raise",
        help="NaN or infinite rewards: stop the trial with an error (default) or drop the samples",
    )
    run.add_argument("--label", default="", help="name in legends and tables")
    run.add_argument("--out", type=Path, help="output folder (default runs/<task>_<algo>)")
    run.add_argument("--no-plot", action="store_true", help="do not write figures at the end")
    _add_execution(run)

    plot = sub.add_parser(
        "plot",
        help="figures of one or more run folders",
        description="Write the figures of run folders (curves overlaid).",
    )
    plot.add_argument("folders", nargs="+", type=Path, metavar="DIR", help="run folders")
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

    rep = sub.add_parser(
        "reproduce",
        help="run the paper's configurations, figures and table",
        description="Run the paper's configurations of a task, then write "
        "OUT/figures and OUT/results.md.",
    )
    rep.add_argument("task", choices=["reaching", "table-tennis"], help="task")
    _add_budget(rep, full=False)
    rep.add_argument("--out", type=Path, help="output folder (default runs/reproduce_<task>)")
    _add_execution(rep)
    parser.commands.update(run=run, plot=plot, reproduce=rep)
    return parser


def _config_from_args(args: argparse.Namespace) -> ExperimentConfig:
    algo = ALGORITHMS[args.algo]
    params = {}
    for name, (flag, _, _) in _PARAM_FLAGS.items():
        value = getattr(args, name)
        if value is None:
            continue
        if name not in algo.params:
            valid = ", ".join(_PARAM_FLAGS[p][0] for p in algo.params)
            raise UsageError(f"{flag} does not apply to --algo {args.algo} (its flags: {valid})")
        params[name] = value
    task_options = _task_options(args)
    return ExperimentConfig(
        task=args.task,
        algorithm=args.algo,
        task_options=task_options,
        params=params,
        components=args.components,
        iterations=args.iterations,
        samples=args.samples,
        max_samples=args.max_samples,
        trials=args.trials,
        seed=args.seed,
        eval_samples=args.eval_samples,
        workers=args.workers,
        nonfinite=args.nonfinite,
        label=args.label,
    )


def _task_options(args: argparse.Namespace) -> dict[str, str]:
    if args.tracking is None:
        return {}
    if args.task != "reaching":
        raise UsageError(f"--tracking applies to the reaching task only, not {args.task}")
    return {"tracking": args.tracking}


def _failure_line(prog: str, folder: Path, index: int, message: str) -> str:
    """``<prog>: trial N failed: ...``, pointing to the traceback when the status file holds one."""
    from ..experiments.checkpoint import read_status
    from ..experiments.results import trial_folder

    where = trial_folder(folder, index)
    status = None
    with contextlib.suppress(Exception):
        status = read_status(where)
    hint = f" (traceback in {where}/status.json)" if status and "traceback" in status else ""
    return f"{prog}: trial {index} failed: {message}{hint}"


def _report(outcomes: list, prog: str) -> int:
    status = 0
    for outcome in outcomes:
        done = len(outcome.completed)
        print(
            f"{outcome.config.display_label}: {done}/{outcome.config.trials} trials completed "
            f"in {outcome.folder}"
        )
        for index, message in sorted(outcome.failed.items()):
            print(_failure_line(prog, outcome.folder, index, message), file=sys.stderr)
            status = 1
    return status


def _warn(prog: str, warnings: Sequence[str]) -> None:
    for warning in warnings:
        print(f"{prog}: warning: {warning}", file=sys.stderr)


def _cmd_run(args: argparse.Namespace) -> int:
    from ..experiments.plots import plot_runs
    from ..experiments.results import load_run, untrained_warning
    from ..experiments.runner import run_experiment

    config = _config_from_args(args)
    out = args.out or Path("runs") / f"{config.task}_{config.algorithm}"
    outcome = run_experiment(
        config,
        out,
        restart=args.restart,
        progress=not args.no_progress,
        checkpoint_every=args.checkpoint_every,
    )
    status = _report([outcome], "ladips run")
    if outcome.completed:
        run = load_run(out)
        _warn("ladips run", [w for w in [untrained_warning(run)] if w is not None])
        if not args.no_plot:
            for path in plot_runs([run], out / "figures"):
                print(path)
    return status


def _common_parent(folders: Sequence[Path]) -> Path:
    parts = [f.resolve().parts for f in folders]
    common = []
    for level in zip(*parts, strict=False):
        if len(set(level)) != 1:
            break
        common.append(level[0])
    return Path(*common) if common else Path.cwd()


def _cmd_plot(args: argparse.Namespace) -> int:
    from ..experiments.plots import check_trial, plot_runs
    from ..experiments.results import load_run

    for folder in args.folders:
        if not (folder / "run.json").exists():
            raise UsageError(f"{folder} is not a run folder (no run.json)")
    runs = [load_run(folder) for folder in args.folders]
    if args.out is not None:
        out = args.out
    elif len(args.folders) == 1:
        out = args.folders[0] / "figures"
    else:
        out = _common_parent(args.folders) / "figures"
    try:
        check_trial(runs, args.trial)
    except ValueError as err:
        raise UsageError(f"--trial {args.trial}: {str(err).removeprefix('trial: ')}") from None
    for path in plot_runs(runs, out, trial=args.trial, statistics=(args.statistic,)):
        print(path)
    return 0


def _cmd_reproduce(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from ..experiments.reproduce import reproduce

    overrides = {
        name: getattr(args, name)
        for name in ("trials", "iterations", "samples")
        if getattr(args, name) is not None
    }
    if args.tracking is not None:
        overrides["task_options"] = _task_options(args)
    out = args.out or Path("runs") / f"reproduce_{args.task}"
    result = reproduce(
        args.task,
        out,
        command=shlex.join(["ladips", *argv]),
        restart=args.restart,
        progress=not args.no_progress,
        checkpoint_every=args.checkpoint_every,
        seed=args.seed,
        workers=args.workers,
        **overrides,
    )
    status = _report(result.outcomes, "ladips reproduce")
    _warn("ladips reproduce", result.warnings)
    for path in result.figures:
        print(path)
    if result.table is not None:
        print(result.table)
        print(result.table.read_text(encoding="utf-8"))
    return status


def _os_error(err: OSError) -> str:
    """``<file>: <reason>`` of an OSError (its text if it names no file)."""
    if err.filename is None or not err.strerror:
        return str(err)
    target = f" -> {err.filename2}" if err.filename2 is not None else ""
    return f"{err.filename}{target}: {err.strerror}"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ladips`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    prog = f"ladips {args.command}"
    from ..experiments.checkpoint import CheckpointMismatch
    from ..experiments.results import ResultFileError
    from ..experiments.runner import TrialInterrupted, sigterm_raises

    try:
        with sigterm_raises():
            if args.command == "run":
                return _cmd_run(args)
            if args.command == "plot":
                return _cmd_plot(args)
            return _cmd_reproduce(args, argv)
    except (UsageError, ConfigError, CheckpointMismatch) as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except (ResultFileError, ImportError) as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 1
    except OSError as err:  # a folder that cannot be made, a full disk, ...
        print(f"{prog}: error: {_os_error(err)}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, TrialInterrupted) as err:
        print(f"{prog}: interrupted; run the same command again to resume", file=sys.stderr)
        return 143 if isinstance(err, TrialInterrupted) else 130
