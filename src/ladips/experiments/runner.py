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
import os
import re
import shutil
import socket
import threading
import time
import traceback
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
from .trial import TrialState, finish, start_trial, step

__all__ = [
    "ExperimentOutcome",
    "TrialBusy",
    "TrialInterrupted",
    "default_backend",
    "execute_trial",
    "prepare_run_folder",
    "run_experiment",
    "run_experiments",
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
    config: ExperimentConfig, index: int, run_folder: str | os.PathLike, checkpoint_every: int = 1
) -> dict[str, Any]:
    """Run (or resume, or skip if finished) trial ``index`` of ``config`` in ``run_folder``.

    Any error — also while resuming (a corrupt checkpoint or result file, another configuration's
    checkpoint) — marks the trial failed with its traceback in ``status.json``; Ctrl-C and SIGTERM
    mark it interrupted. Only a trial that another live process runs (:class:`TrialBusy`) is left
    untouched.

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
            task = build_task(config)
            state = load_checkpoint(folder, config, index)
            resumed = None if state is None else state.iteration
            if state is None:
                state = start_trial(config, index, task)
            _run_iterations(folder, state, task, every)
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


def _run_iterations(folder: Path, state: TrialState, task: Task, every: int) -> None:
    """Iterate ``state`` to the end with checkpoints and heartbeats, then write the results.

    A checkpoint is written after every evaluated iteration (``eval_every``: every iteration by
    default) that is a multiple of ``every``, and after the last: a checkpoint holds every
    iteration's metrics, so a trial of thousands of short iterations (SVSL) would otherwise spend
    its time writing them."""
    total = state.config.iterations
    write_status(folder, "running", iteration=state.iteration, iterations=total)
    beat = time.monotonic()
    while not state.done:
        step(state, task)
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
    restart: bool = False,
    progress: bool = True,
    checkpoint_every: int = 1,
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
        Default: the first configuration's ``workers`` (0 = all cores).
    restart : bool
        Discard earlier trials in the folders instead of resuming them.
    progress : bool
        Show progress bars (tqdm; off when stderr is not a terminal).
    checkpoint_every : int
        Checkpoint every this many iterations (1 = every iteration).

    Returns
    -------
    outcomes : list of ExperimentOutcome
        One per experiment: completed trials and failed ones with their error. Interrupting
        (Ctrl-C, SIGTERM) cancels the pending trials, stops the running ones (marked interrupted)
        and re-raises ``KeyboardInterrupt`` or :class:`TrialInterrupted`.
    """
    _check_every(checkpoint_every)
    if executor is not None and not isinstance(executor, Executor):
        raise ValueError(
            f"executor must implement the Executor protocol (name, workers, submit, shutdown, "
            f"terminate), got {type(executor).__name__}"
        )
    for config, _ in experiments:
        check_available(config)
    outcomes = []
    for config, folder in experiments:
        prepare_run_folder(folder, config, restart)
        outcomes.append(ExperimentOutcome(Path(folder), config))
    jobs = [(o.folder, o.config, i) for o in outcomes for i in range(o.config.budget.trials)]
    own = executor is None
    if executor is None:
        count = experiments[0][0].workers if workers is None else workers
        executor = _make_executor(backend, executor_options, count)
    try:
        _run_jobs(executor, jobs, {o.folder: o for o in outcomes}, checkpoint_every, progress)
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    return outcomes


def _make_executor(
    backend: str | None, executor_options: Mapping[str, Any] | None, workers: int
) -> Executor:
    """The executor of ``backend`` (default: :func:`default_backend`'s) with ``workers`` jobs."""
    chosen, options = _BACKEND.get()
    if backend is not None:
        chosen, options = backend, {}
    if executor_options is not None:
        options = dict(executor_options)
    return make_executor(chosen, workers, **options)


def _run_jobs(
    executor: Executor,
    jobs: list[tuple[Path, ExperimentConfig, int]],
    outcome_of: dict[Path, ExperimentOutcome],
    checkpoint_every: int,
    progress: bool,
) -> None:
    """Submit every (folder, configuration, trial) job, record each one's outcome; on an
    interrupt cancel the pending jobs and stop the running ones, then re-raise."""
    futures = []
    try:
        with _Progress(jobs, progress):
            for folder, config, index in jobs:
                futures.append(
                    executor.submit(execute_trial, config, index, folder, checkpoint_every)
                )
            for (folder, _, index), future in zip(jobs, futures, strict=True):
                outcome = outcome_of[folder]
                try:
                    summary = future.result()
                    outcome.completed.append(index)
                    if isinstance(summary, dict) and summary.get("state") == "skipped":
                        outcome.skipped.append(index)
                except Exception as err:
                    outcome.failed[index] = f"{type(err).__name__}: {err}"
    except BaseException as err:
        for future in futures:
            future.cancel()
        if isinstance(err, TrialInterrupted | KeyboardInterrupt):
            executor.terminate()  # the signal reached only this process: pass it on to the workers
        raise


def run_experiment(
    config: ExperimentConfig, folder: str | os.PathLike, **kwargs: Any
) -> ExperimentOutcome:
    """Run every unfinished trial of one experiment (see :func:`run_experiments`)."""
    return run_experiments([(config, folder)], **kwargs)[0]
