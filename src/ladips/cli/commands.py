"""One function per ``ladips`` sub-command: parsed arguments in, exit status out.

A bad argument raises :class:`~ladips.cli.flags.UsageError` (or the configuration's
:class:`~ladips.experiments.config.ConfigError`); :func:`ladips.cli.main.main` turns it into one line
on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..experiments.registry import TASKS
from .flags import Flags, UsageError, config_from_args, task_options

__all__ = ["plot", "render", "reproduce", "run", "sweep", "table"]


def _executor_options(args: argparse.Namespace) -> dict[str, Any]:
    """``make_executor`` options of ``--backend`` / ``--address``."""
    if args.address is None:
        return {}
    if args.backend != "ray":
        raise UsageError(f"--address applies to --backend ray, not --backend {args.backend}")
    return {"address": args.address}


def _announcer(prog: str) -> Any:
    """Prints the runner's line on how the cores are shared, once, on stderr."""

    def announce(line: str) -> None:
        print(f"{prog}: {line}", file=sys.stderr)

    return announce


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


def _folder_name(name: str) -> str:
    """A registered name as is; an import path by its class name (``pkg.mod:MyTask`` -> ``MyTask``)."""
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", name.rsplit(":", 1)[-1])


def _run_folders(folders: Sequence[Path]) -> list[Any]:
    from ..experiments.results import load_run

    for folder in folders:
        if not (folder / "run.json").exists():
            raise UsageError(f"{folder} is not a run folder (no run.json)")
    return [load_run(folder) for folder in folders]


def _common_parent(folders: Sequence[Path]) -> Path:
    parts = [f.resolve().parts for f in folders]
    common = []
    for level in zip(*parts, strict=False):
        if len(set(level)) != 1:
            break
        common.append(level[0])
    return Path(*common) if common else Path.cwd()


# ---------------------------------------------------------------------------- the commands


def run(args: argparse.Namespace, flags: Flags) -> int:
    """``ladips run``: the trials of one configuration, then its figures."""
    from ..experiments.plots import plot_runs
    from ..experiments.results import load_run, untrained_warning
    from ..experiments.runner import run_experiment

    config = config_from_args(args, flags)
    name = f"{_folder_name(config.task)}_{_folder_name(config.algorithm)}"
    out = args.out or Path("runs") / name
    outcome = run_experiment(
        config,
        out,
        backend=args.backend,
        executor_options=_executor_options(args),
        restart=args.restart,
        progress=not args.no_progress,
        checkpoint_every=args.checkpoint_every,
        tensorboard=args.tensorboard,
        announce=_announcer("ladips run"),
    )
    status = _report([outcome], "ladips run")
    if outcome.completed:
        results = load_run(out)
        _warn("ladips run", [w for w in [untrained_warning(results)] if w is not None])
        if not args.no_plot:
            for path in plot_runs([results], out / "figures"):
                print(path)
    return status


def plot(args: argparse.Namespace) -> int:
    """``ladips plot``: the figures of run folders (or of sweep folders)."""
    from ..experiments.plots import check_trial, plot_runs
    from ..experiments.sweep import is_sweep_folder

    if args.sweep or (len(args.folders) == 1 and is_sweep_folder(args.folders[0])):
        return _plot_sweep(args)
    runs = _run_folders(args.folders)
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


def _plot_sweep(args: argparse.Namespace) -> int:
    from ..experiments.plots import plot_sweep
    from ..experiments.sweep import is_sweep_folder

    for folder in args.folders:
        if not is_sweep_folder(folder):
            raise UsageError(f"{folder} is not a sweep folder (no sweep.json)")
    if args.trial is not None or args.statistic != "mean":
        raise UsageError("--trial and --statistic apply to run folders, not to sweeps")
    for folder in args.folders:
        out = args.out if args.out is not None and len(args.folders) == 1 else None
        for path in plot_sweep(folder, out if out is not None else folder / "figures"):
            print(path)
    return 0


def sweep(args: argparse.Namespace) -> int:
    """``ladips sweep``: every configuration of a sweep file, then the sweep's figures."""
    from ..experiments.plots import plot_sweep
    from ..experiments.sweep import load_sweep, run_sweep

    spec = load_sweep(args.spec)
    out = Path(args.out or spec.out or Path("runs") / "sweep")
    for values, reason in spec.invalid:
        shown = ", ".join(f"{k}={v}" for k, v in values.items())
        print(f"ladips sweep: skipped {shown}: {reason}", file=sys.stderr)
    print(
        f"{len(spec.points)} configurations × trials = {spec.trials} trials into {out}",
        file=sys.stderr,
    )
    result = run_sweep(
        spec,
        out,
        backend=args.backend,
        executor_options=_executor_options(args),
        workers=args.workers or None,
        rollout_workers=args.rollout_workers,
        restart=args.restart,
        progress=not args.no_progress,
        checkpoint_every=args.checkpoint_every,
        tensorboard=args.tensorboard,
        announce=_announcer("ladips sweep"),
    )
    status = _report(result.outcomes, "ladips sweep")
    failed = sum(len(v) for v in result.failed.values())
    print(
        f"sweep: {result.completed} trials completed ({result.skipped} were complete before), "
        f"{failed} failed"
    )
    if result.completed and not args.no_plot:
        for path in plot_sweep(out):
            print(path)
    return status


def render(args: argparse.Namespace) -> int:
    """``ladips render``: pictures and a video of a finished run's final policy."""
    from ..experiments.render import render_run

    _run_folders([args.folder])
    try:
        paths = render_run(
            args.folder,
            args.out,
            trial=args.trial,
            width=args.width,
            height=args.height,
            seed=args.seed,
        )
    except ValueError as err:
        raise UsageError(str(err)) from None
    for path in paths:
        print(path)
    return 0


def table(args: argparse.Namespace) -> int:
    """``ladips table``: the Markdown results table of run folders."""
    from .._io import atomic_write_text
    from ..experiments.reproduce import results_table

    text = results_table(_run_folders(args.folders))
    if args.out is not None:
        atomic_write_text(args.out, text)
    print(text, end="")
    return 0


def reproduce(args: argparse.Namespace, argv: Sequence[str], flags: Flags) -> int:
    """``ladips reproduce``: the paper's configurations of a task, figures and table."""
    from ..experiments.reproduce import paper_task
    from ..experiments.reproduce import reproduce as run_paper
    from ..experiments.runner import default_backend, default_run_options

    overrides: dict[str, Any] = {
        name: getattr(args, name)
        for name in ("trials", "iterations", "samples")
        if getattr(args, name) is not None
    }
    options = task_options(args, flags, TASKS[paper_task(args.task)])
    if options:
        overrides["task_options"] = options
    if args.rollout_workers is not None:
        overrides["rollout_workers"] = args.rollout_workers
    out = args.out or Path("runs") / f"reproduce_{args.task}"
    run_options = default_run_options(
        tensorboard=args.tensorboard, announce=_announcer("ladips reproduce")
    )
    with default_backend(args.backend, **_executor_options(args)), run_options:
        result = run_paper(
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
