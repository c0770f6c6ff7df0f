"""Run the trials of one or several experiments into their folders, resumably, with progress bars.

:func:`execute_trial` is the job an executor runs (in any process): it resumes its trial from the
checkpoint if there is one, checkpoints and refreshes its status every iteration, and writes the
results at the end. :func:`run_experiments` submits the unfinished trials of every experiment to one
executor (so that all cores stay busy across experiments) and shows an overall progress bar and one
per running trial, fed by the trials' status files — which works for any executor that shares the
file system.

Resuming is the default: completed trials are kept, unfinished ones continue from their checkpoint,
stray temporary files are removed on start. ``restart=True`` discards a folder's earlier trials. A
folder that holds a run of a different configuration is refused.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import os
import re
import shutil
import socket
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, cast

from .._io import clean_temporary_files
from ..tasks.protocol import Task
from .checkpoint import (
    CHECKPOINT,
    CheckpointMismatch,
    load_checkpoint,
    read_status,
    save_checkpoint,
    write_status,
)
from .config import ExperimentConfig, config_changes
from .executor import (
    Executor,
    TrialInterrupted,
    make_executor,
    sigterm_raises,
    single_threaded,
)
from .factory import build_task, check_available
from .figures import figure_paths
from .results import (
    RESULT_JSON,
    RUN_JSON,
    ResultFileError,
    load_trial,
    read_json,
    trial_folder,
    write_run_info,
    write_trial_result,
)
from .rollouts import ParallelEvaluation
from .tensorboard import MetricsWriter, require_writer, trial_log_dir
from .trial import TrialState, finish, start_trial, step

__all__ = [
    "CoreShare",
    "ExperimentOutcome",
    "TrialBusy",
    "TrialInterrupted",
    "default_backend",
    "default_run_options",
    "execute_trial",
    "prepare_run_folder",
    "run_experiment",
    "run_experiments",
    "share_cores",
    "sigterm_raises",
]

HEARTBEAT = 1.0
"""Seconds between two refreshes of a running trial's status file (each is an fsync'ed write)."""

STALE_AFTER = 120.0
"""Seconds without heartbeat after which a 'running' trial of a live process counts as stale."""

_TRIAL_DIR = re.compile(r"trial_\d{3}")
"""Names of the trial folders (:func:`~ladips.experiments.results.trial_folder`)."""


class TrialBusy(RuntimeError):
    """The trial is being run by another live process (its status file is left alone)."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _check_not_running_elsewhere(folder: Path) -> None:
    status = read_status(folder)
    if status is None or status.get("state") != "running" or status.get("pid") == os.getpid():
        return
    fresh = time.time() - float(status.get("updated", 0)) < STALE_AFTER
    same_host = status.get("host") == socket.gethostname()
    if fresh and same_host and _pid_alive(int(status.get("pid", -1))):
        raise TrialBusy(
            f"{folder}: trial is being run by process {status['pid']} (heartbeat "
            f"{time.time() - status['updated']:.0f} s ago); stop it first"
        )


def _completed(folder: Path, config: ExperimentConfig) -> bool:
    """Whether ``folder`` holds the finished results of ``config``.

    Raises
    ------
    CheckpointMismatch
        If they are the results of another configuration.
    ResultFileError
        If a result file is truncated or corrupt (never silently recomputed over).
    """
    if not (folder / RESULT_JSON).exists():
        return False
    _, meta = load_trial(folder)
    if meta.get("trial_hash") != config.trial_hash():
        raise CheckpointMismatch(
            f"{folder / RESULT_JSON}: results of another configuration "
            f"({config_changes(meta.get('config', {}), config)}); use --restart"
        )
    return True


def _final_status(folder: Path, state: str, iteration: int, total: int, **info: Any) -> None:
    """Record why a trial stopped; a failing write (e.g. a full disk) must not hide the error."""
    with contextlib.suppress(OSError):
        write_status(folder, state, iteration=iteration, iterations=total, **info)


def _check_every(checkpoint_every: int) -> int:
    if isinstance(checkpoint_every, bool) or not isinstance(checkpoint_every, int):
        raise ValueError(f"checkpoint_every must be an integer, got {checkpoint_every!r}")
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be ≥ 1, got {checkpoint_every}")
    return checkpoint_every


def execute_trial(
    config: ExperimentConfig,
    index: int,
    run_folder: str | os.PathLike,
    checkpoint_every: int = 1,
    tensorboard: bool = False,
    rollout_backend: str = "local",
) -> dict[str, Any]:
    """Run (or resume, or skip if finished) trial ``index`` of ``config`` in ``run_folder``.

    Any error — also while resuming (a corrupt checkpoint or result file, another configuration's
    checkpoint) — marks the trial failed with its traceback in ``status.json``; Ctrl-C and SIGTERM
    mark it interrupted. Only a trial that another live process runs (:class:`TrialBusy`) is left
    untouched.

    With ``config.rollout_workers`` > 1 the trial's task evaluates each batch in that many rollout
    workers (:class:`~ladips.experiments.rollouts.ParallelEvaluation` on ``rollout_backend``:
    ``"local"`` processes or ``"ray"`` actors), stopped when the trial ends however it ends; the
    results are those of the serial trial. ``tensorboard``: every iteration's metrics and phase
    timings go to ``run_folder/tensorboard/trial_NNN`` as well
    (:class:`~ladips.experiments.tensorboard.MetricsWriter`; a view only, not read to resume).

    Returns
    -------
    summary : dict
        ``index``, ``state`` ("completed" or "skipped") and ``resumed_from`` (iteration, or None).
    """
    every = _check_every(checkpoint_every)
    folder = trial_folder(run_folder, index)
    folder.mkdir(parents=True, exist_ok=True)
    total = config.budget.iterations
    state = None
    with sigterm_raises(), single_threaded():  # the same numbers whatever the machine's cores
        try:
            _check_not_running_elsewhere(folder)
            clean_temporary_files(folder)
            if _completed(folder, config):
                return {"index": index, "state": "skipped", "resumed_from": None}
            with contextlib.ExitStack() as stack:  # workers and writer end with the trial
                task: Task = build_task(config)
                if config.rollout_workers > 1:
                    parallel = ParallelEvaluation(
                        functools.partial(build_task, config),
                        config.rollout_workers,
                        backend=rollout_backend,
                        local=task,
                    )
                    task = cast(Task, stack.enter_context(parallel))  # read-only dims
                state = load_checkpoint(folder, config, index)
                resumed = None if state is None else state.iteration
                if state is None:
                    state = start_trial(config, index, task)
                writer = None
                if tensorboard:
                    log_dir = trial_log_dir(run_folder, index)
                    writer = stack.enter_context(MetricsWriter(log_dir, start=state.iteration))
                _run_iterations(folder, state, task, every, writer)
        except TrialBusy:
            raise
        except (KeyboardInterrupt, TrialInterrupted) as err:
            done = 0 if state is None else state.iteration
            _final_status(folder, "interrupted", done, total, reason=repr(err))
            raise
        except BaseException:
            done = 0 if state is None else state.iteration
            _final_status(folder, "failed", done, total, traceback=traceback.format_exc())
            raise
    return {"index": index, "state": "completed", "resumed_from": resumed}


def _run_iterations(
    folder: Path, state: TrialState, task: Task, every: int, writer: MetricsWriter | None = None
) -> None:
    """Iterate ``state`` to the end with checkpoints and heartbeats (and the iterations' metrics
    to ``writer``), then write the results.

    A checkpoint is written after every evaluated iteration (``eval_every``: every iteration by
    default) that is a multiple of ``every``, and after the last: a checkpoint holds every
    iteration's metrics, so a trial of thousands of short iterations (SVSL) would otherwise spend
    its time writing them."""
    total = state.config.iterations
    write_status(folder, "running", iteration=state.iteration, iterations=total)
    beat = time.monotonic()
    while not state.done:
        # the phases are timed for the writer only (a step replaced in a test takes two arguments)
        timing: dict[str, float] = {}
        record = step(state, task) if writer is None else step(state, task, timing)
        if writer is not None:  # before the checkpoint: a resumed writer overwrites, never skips
            writer.write(state.iteration - 1, record, timing)
        due = state.iteration % every == 0 and state.config.is_evaluated(state.iteration)
        if due or state.done:
            save_checkpoint(folder, state)
        if time.monotonic() - beat >= HEARTBEAT:
            write_status(folder, "running", iteration=state.iteration, iterations=total)
            beat = time.monotonic()
    result = finish(state, task)
    write_trial_result(result, folder)
    write_status(folder, "completed", iteration=state.iteration, iterations=total)
    (folder / CHECKPOINT).unlink(missing_ok=True)


def _discard_run(folder: Path) -> None:
    """Delete the trials and figures of the run in ``folder`` — only if it is a run folder (it has
    ``run.json``), and only the ``trial_NNN`` folders and the figure files this package writes."""
    if not (folder / RUN_JSON).is_file():
        return
    for sub in folder.iterdir():
        if _TRIAL_DIR.fullmatch(sub.name) and sub.is_dir() and not sub.is_symlink():
            shutil.rmtree(sub)
    figures = folder / "figures"
    for path in figure_paths(figures):
        path.unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        figures.rmdir()  # only if nothing else is in it


def prepare_run_folder(folder: str | os.PathLike, config: ExperimentConfig, restart: bool) -> None:
    """Create ``folder`` for ``config``: refuse one of another configuration (unless ``restart``,
    which discards its trials and figures), clean stray temporary files, write ``run.json`` (whose
    trial count is the largest ever run there, so that a rerun with fewer trials hides none)."""
    folder = Path(folder)
    info_path = folder / RUN_JSON
    trials = config.budget.trials
    if info_path.exists() and not restart:
        info = read_json(info_path)
        if info.get("trial_hash") != config.trial_hash():
            raise CheckpointMismatch(
                f"{folder} holds a run of another configuration "
                f"({config_changes(info.get('config', {}), config)}); "
                "use --restart to discard it or another --out folder"
            )
        earlier = info.get("config", {}).get("trials")
        if isinstance(earlier, int) and earlier > trials:
            trials = earlier
    if restart and folder.exists():
        _discard_run(folder)
    folder.mkdir(parents=True, exist_ok=True)
    clean_temporary_files(folder)
    write_run_info(folder, config if trials == config.trials else config.replace(trials=trials))


@dataclass
class ExperimentOutcome:
    """What happened to the trials of one experiment."""

    folder: Path
    config: ExperimentConfig
    completed: list[int] = field(default_factory=list)
    failed: dict[int, str] = field(default_factory=dict)
    skipped: list[int] = field(default_factory=list)
    """The completed trials that were complete before (found finished, not run again)."""


_BACKEND: contextvars.ContextVar[tuple[str, dict[str, Any]]] = contextvars.ContextVar(
    "ladips_backend", default=("local", {})
)


@contextlib.contextmanager
def default_backend(backend: str, **options: Any) -> Iterator[None]:
    """Make ``backend`` (with ``options``, e.g. ``address=``) the executor backend of every
    :func:`run_experiments` call in the block that names none — also those made by library code
    such as :func:`~ladips.experiments.reproduce.reproduce` (the command line's ``--backend``)."""
    if not isinstance(backend, str) or not backend:
        raise ValueError(f"backend must be a non-empty string, got {backend!r}")
    token = _BACKEND.set((backend, dict(options)))
    try:
        yield
    finally:
        _BACKEND.reset(token)


_RUN_OPTIONS: contextvars.ContextVar[Mapping[str, Any]] = contextvars.ContextVar(
    "ladips_run_options", default=MappingProxyType({})
)


@contextlib.contextmanager
def default_run_options(
    *, tensorboard: bool | None = None, announce: Callable[[str], None] | None = None
) -> Iterator[None]:
    """Make ``tensorboard`` and ``announce`` the defaults of every :func:`run_experiments` call in
    the block that gives none — also those made by library code such as
    :func:`~ladips.experiments.reproduce.reproduce` (the command line's ``--tensorboard`` and its
    line on how the cores are shared)."""
    if tensorboard is not None and not isinstance(tensorboard, bool):
        raise ValueError(f"tensorboard must be True or False, got {tensorboard!r}")
    if announce is not None and not callable(announce):
        raise ValueError(f"announce must be a callable taking one line, got {announce!r}")
    options = {
        k: v for k, v in (("tensorboard", tensorboard), ("announce", announce)) if v is not None
    }
    token = _RUN_OPTIONS.set({**_RUN_OPTIONS.get(), **options})
    try:
        yield
    finally:
        _RUN_OPTIONS.reset(token)


def _cores() -> int:
    """The cores this process may run on."""
    with contextlib.suppress(AttributeError, OSError):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


@dataclass(frozen=True)
class CoreShare:
    """How a run shares its cores (:func:`share_cores`).

    Attributes
    ----------
    trials : int
        Trials that run at a time.
    rollout_workers : int
        Rollout workers of each trial (1: the trial evaluates its rollouts itself).
    cores : int
        Cores of the executor (a Ray cluster: its CPUs).
    pool : int or None
        The size of the local pool to build (None: the executor's own size).
    """

    trials: int
    rollout_workers: int
    cores: int
    pool: int | None = None

    @property
    def oversubscribed(self) -> bool:
        """Whether trials × rollout workers exceed the cores."""
        return self.trials * self.rollout_workers > self.cores

    def line(self) -> str:
        """``"2 trials at a time × 2 rollout workers each on 4 cores"`` (and a warning if the
        product exceeds the cores)."""
        text = (
            f"{_plural(self.trials, 'trial')} at a time × "
            f"{_plural(self.rollout_workers, 'rollout worker')} each on {_plural(self.cores, 'core')}"
        )
        if self.oversubscribed:
            text += (
                f" (oversubscribed: {self.trials * self.rollout_workers} processes compete for "
                f"{self.cores} cores; fewer --workers or --rollout-workers would not be slower)"
            )
        return text


def share_cores(
    workers: int, rollout_workers: int, *, cores: int, trials: int, backend: str = "local"
) -> CoreShare:
    """The rule: trials at a time × rollout workers per trial ≤ cores.

    A trial with rollout workers mostly waits for them (and they wait while it updates), so it
    counts ``rollout_workers`` cores, not one more.

    Parameters
    ----------
    workers : int
        Trials at a time asked for (``--workers``; 0 = as many as the cores allow). A local pool
        gets ``max(1, cores // rollout_workers)`` for 0; a number given is kept (and
        :attr:`CoreShare.oversubscribed` says if it is too many). On Ray (``backend="ray"``,
        ``cores`` the cluster's CPUs) at most ``max(1, cores // rollout_workers)`` trials run at a
        time: the runner submits the next when one ends; a trial's own CPU is free while it waits
        for its actors (Ray lends the CPU of a task blocked in ``ray.get``).
    rollout_workers : int
        Rollout workers per trial (≥ 1).
    cores : int
        Cores of this machine (local) or CPUs of the cluster (Ray), ≥ 1.
    trials : int
        Trials of the run (no more run at a time).
    backend : str
        The executor's name (``"ray"`` or any local one).

    Raises
    ------
    ValueError
        On Ray, if one trial's rollout workers need more CPUs than the cluster has (its actors
        would wait forever).
    """
    if (
        isinstance(rollout_workers, bool)
        or not isinstance(rollout_workers, int)
        or rollout_workers < 1
    ):
        raise ValueError(f"rollout_workers must be an integer ≥ 1, got {rollout_workers!r}")
    if backend == "ray":
        if rollout_workers > cores:
            raise ValueError(
                f"rollout_workers: {rollout_workers} Ray actors per trial need "
                f"{rollout_workers} CPUs; the cluster has {cores}"
            )
        at_once = cores if rollout_workers == 1 else max(1, cores // rollout_workers)
        return CoreShare(max(1, min(at_once, trials)), rollout_workers, cores)
    pool = None
    at_once = workers or cores
    if workers == 0 and rollout_workers > 1:
        pool = at_once = max(1, cores // rollout_workers)
    return CoreShare(max(1, min(at_once, trials)), rollout_workers, cores, pool)


class _Progress:
    """An overall bar and one bar per running trial, updated from the status files by a thread."""

    def __init__(self, jobs: list[tuple[Path, ExperimentConfig, int]], enabled: bool) -> None:
        self.jobs = jobs
        self.enabled = enabled
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> _Progress:
        if self.enabled and self.jobs:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def _iteration(self, folder: Path) -> tuple[int, str | None]:
        try:
            status = read_status(folder)
        except (ResultFileError, OSError):
            return 0, None
        if status is None:
            return 0, None
        return int(status.get("iteration", 0)), status.get("state")

    def _run(self) -> None:
        from tqdm.auto import tqdm

        # the budget fields are ints once the configuration is built
        total = sum(config.budget.iterations for _, config, _ in self.jobs)
        overall = tqdm(
            total=total, desc="all trials", unit="it", position=0, dynamic_ncols=True, disable=None
        )
        bars: dict[int, Any] = {}
        slots: dict[int, int] = {}  # screen line of each bar
        seen = [0] * len(self.jobs)
        while True:
            stopping = self._stop.is_set()
            for k, (folder, config, index) in enumerate(self.jobs):
                done, state = self._iteration(trial_folder(folder, index))
                if done > seen[k]:
                    overall.update(done - seen[k])
                    seen[k] = done
                if state == "running" and k not in bars and not stopping:
                    slot = min(set(range(1, len(bars) + 2)) - set(slots.values()))
                    slots[k] = slot
                    bars[k] = tqdm(
                        total=config.iterations,
                        initial=done,
                        unit="it",
                        leave=False,
                        desc=f"{config.display_label} #{index}",
                        position=slot,
                        dynamic_ncols=True,
                        disable=None,
                    )
                if k in bars:
                    bars[k].update(done - bars[k].n)
                    if state != "running" or stopping:
                        bars.pop(k).close()
                        slots.pop(k)
            if stopping:
                break
            self._stop.wait(0.5)
        overall.close()


def run_experiments(
    experiments: Sequence[tuple[ExperimentConfig, str | os.PathLike]],
    *,
    executor: Executor | None = None,
    backend: str | None = None,
    executor_options: Mapping[str, Any] | None = None,
    workers: int | None = None,
    rollout_workers: int | None = None,
    restart: bool = False,
    progress: bool = True,
    checkpoint_every: int = 1,
    tensorboard: bool | None = None,
    announce: Callable[[str], None] | None = None,
) -> list[ExperimentOutcome]:
    """Run every unfinished trial of several experiments on one executor.

    Parameters
    ----------
    experiments : sequence of (ExperimentConfig, folder)
    executor : Executor, optional
        Where the trials run (left running for the caller to shut down). Default:
        ``make_executor(backend, workers)`` (:func:`~ladips.experiments.executor.make_executor`),
        shut down at the end.
    backend : str, optional
        The executor backend when no ``executor`` is given (``"local"``: this process or a local
        process pool; ``"ray"``: a Ray cluster). Default: the one set by :func:`default_backend`,
        else ``"local"``.
    executor_options : mapping, optional
        Options of the backend (``"ray"``: ``address``); default those of :func:`default_backend`.
    workers : int, optional
        Default: the first configuration's ``workers`` (0 = all cores; with rollout workers, as
        many trials as the cores hold, :func:`share_cores`).
    rollout_workers : int, optional
        Rollout workers per trial for every configuration (not hashed: the results are the same);
        default each configuration's ``rollout_workers``. On a Ray executor they are Ray actors,
        else local processes.
    restart : bool
        Discard earlier trials in the folders instead of resuming them.
    progress : bool
        Show progress bars (tqdm; off when stderr is not a terminal).
    checkpoint_every : int
        Checkpoint every this many iterations (1 = every iteration).
    tensorboard : bool, optional
        Write each trial's per-iteration metrics as TensorBoard event files under
        ``<folder>/tensorboard/trial_NNN`` (:mod:`ladips.experiments.tensorboard`; needs
        ``ladips[tensorboard]``). Default: :func:`default_run_options`'s, else False.
    announce : callable, optional
        Called once before the trials start with one line on how the cores are shared
        (:meth:`CoreShare.line`). Default: :func:`default_run_options`'s, else none.

    Returns
    -------
    outcomes : list of ExperimentOutcome
        One per experiment: completed trials and failed ones with their error. Interrupting
        (Ctrl-C, SIGTERM) cancels the pending trials, stops the running ones (marked interrupted)
        and re-raises ``KeyboardInterrupt`` or :class:`TrialInterrupted`.
    """
    _check_every(checkpoint_every)
    defaults = _RUN_OPTIONS.get()
    tensorboard = bool(defaults.get("tensorboard", False) if tensorboard is None else tensorboard)
    announce = defaults.get("announce") if announce is None else announce
    if executor is not None and not isinstance(executor, Executor):
        raise ValueError(
            f"executor must implement the Executor protocol (name, workers, submit, shutdown, "
            f"terminate), got {type(executor).__name__}"
        )
    if tensorboard:
        require_writer()
    if rollout_workers is not None:
        experiments = [(c.replace(rollout_workers=rollout_workers), f) for c, f in experiments]
    for config, _ in experiments:
        check_available(config)
    outcomes = []
    for config, folder in experiments:
        prepare_run_folder(folder, config, restart)
        outcomes.append(ExperimentOutcome(Path(folder), config))
    jobs = [(o.folder, o.config, i) for o in outcomes for i in range(o.config.budget.trials)]
    most = max((config.rollout_workers for config, _ in experiments), default=1)
    own = executor is None
    share = None
    if executor is None:
        count = experiments[0][0].workers if workers is None else workers
        if _backend_name(backend) != "ray":  # a Ray cluster's CPUs are known once connected
            share = share_cores(count, most, cores=_cores(), trials=len(jobs))
            count = count if share.pool is None else share.pool
        executor = _make_executor(backend, executor_options, count)
    try:
        if share is None:
            share = share_cores(
                executor.workers, most, cores=executor.workers, trials=len(jobs),
                backend=executor.name,
            )  # fmt: skip
        if announce is not None:
            announce(share.line())
        limit = share.trials if executor.name == "ray" and most > 1 else None
        rollout_backend = "ray" if executor.name == "ray" else "local"
        submit = functools.partial(
            _submit_trial, executor, checkpoint_every, tensorboard, rollout_backend
        )
        _run_jobs(submit, executor, jobs, {o.folder: o for o in outcomes}, progress, limit)
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    return outcomes


def _submit_trial(
    executor: Executor,
    checkpoint_every: int,
    tensorboard: bool,
    rollout_backend: str,
    job: tuple[Path, ExperimentConfig, int],
) -> Any:
    folder, config, index = job
    return executor.submit(
        execute_trial, config, index, folder, checkpoint_every, tensorboard, rollout_backend
    )


def _backend_name(backend: str | None) -> str:
    """The backend :func:`_make_executor` will use."""
    return _BACKEND.get()[0] if backend is None else backend


def _make_executor(
    backend: str | None, executor_options: Mapping[str, Any] | None, workers: int
) -> Executor:
    """The executor of ``backend`` (default: :func:`default_backend`'s) with ``workers`` jobs."""
    options = dict(_BACKEND.get()[1]) if backend is None else {}
    if executor_options is not None:
        options = dict(executor_options)
    return make_executor(_backend_name(backend), workers, **options)


POLL = 0.2
"""Seconds between two looks at the running trials when the runner limits how many run at once."""


def _run_jobs(
    submit: Callable[[tuple[Path, ExperimentConfig, int]], Any],
    executor: Executor,
    jobs: list[tuple[Path, ExperimentConfig, int]],
    outcome_of: dict[Path, ExperimentOutcome],
    progress: bool,
    limit: int | None = None,
) -> None:
    """Submit every (folder, configuration, trial) job — at most ``limit`` unfinished at a time,
    the next as one ends (None: all at once) — and record each one's outcome; on an interrupt
    cancel the pending jobs and stop the running ones, then re-raise."""
    futures: list[Any] = []
    try:
        with _Progress(jobs, progress):
            if limit is None:
                futures = [submit(job) for job in jobs]
                for job, future in zip(jobs, futures, strict=True):
                    _record(job, future, outcome_of)
                return
            running: list[int] = []
            while len(futures) < len(jobs) or running:
                while len(futures) < len(jobs) and len(running) < limit:
                    running.append(len(futures))
                    futures.append(submit(jobs[len(futures)]))
                ended = [j for j in running if futures[j].done()]
                for j in ended:
                    running.remove(j)
                    _record(jobs[j], futures[j], outcome_of)
                if not ended:
                    time.sleep(POLL)
            for outcome in outcome_of.values():
                outcome.completed.sort()
                outcome.skipped.sort()
    except BaseException as err:
        for future in futures:
            future.cancel()
        if isinstance(err, TrialInterrupted | KeyboardInterrupt):
            executor.terminate()  # the signal reached only this process: pass it on to the workers
        raise


def _record(
    job: tuple[Path, ExperimentConfig, int], future: Any, outcome_of: dict[Path, ExperimentOutcome]
) -> None:
    """The outcome of one finished (or failed) job into its experiment's outcome."""
    folder, _, index = job
    outcome = outcome_of[folder]
    try:
        summary = future.result()
        outcome.completed.append(index)
        if isinstance(summary, dict) and summary.get("state") == "skipped":
            outcome.skipped.append(index)
    except Exception as err:
        outcome.failed[index] = f"{type(err).__name__}: {err}"


def run_experiment(
    config: ExperimentConfig, folder: str | os.PathLike, **kwargs: Any
) -> ExperimentOutcome:
    """Run every unfinished trial of one experiment (see :func:`run_experiments`)."""
    return run_experiments([(config, folder)], **kwargs)[0]
