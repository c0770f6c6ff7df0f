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
import os
import shutil
import signal
import socket
import threading
import time
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._io import clean_temporary_files
from .checkpoint import (
    CHECKPOINT,
    CheckpointMismatch,
    load_checkpoint,
    read_status,
    save_checkpoint,
    write_status,
)
from .config import ExperimentConfig
from .executor import Executor, make_executor, single_threaded
from .factory import build_task, check_available
from .results import (
    RESULT_JSON,
    RESULT_NPZ,
    RUN_JSON,
    ResultFileError,
    read_json,
    trial_folder,
    write_run_info,
    write_trial_result,
)
from .trial import finish, start_trial, step

__all__ = [
    "ExperimentOutcome",
    "TrialInterrupted",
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


class TrialInterrupted(BaseException):
    """Raised inside a trial on SIGTERM (like KeyboardInterrupt on Ctrl-C)."""


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Turn SIGTERM into :class:`TrialInterrupted` while the block runs (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise TrialInterrupted(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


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
        raise RuntimeError(
            f"{folder}: trial is being run by process {status['pid']} (heartbeat "
            f"{time.time() - status['updated']:.0f} s ago); stop it first"
        )


def _completed(folder: Path, config: ExperimentConfig) -> bool:
    """Whether ``folder`` holds the finished results of ``config`` (refuses another config's)."""
    if not (folder / RESULT_JSON).exists():
        return False
    meta = read_json(folder / RESULT_JSON)
    if meta.get("trial_hash") != config.trial_hash():
        raise CheckpointMismatch(
            f"{folder / RESULT_JSON}: results of another configuration "
            f"(hash {meta.get('trial_hash')}, now {config.trial_hash()}); use --restart"
        )
    if not (folder / RESULT_NPZ).exists():
        raise ResultFileError(f"{folder / RESULT_NPZ}: file not found")
    return True


def _final_status(folder: Path, state: str, iteration: int, total: int, **info: Any) -> None:
    """Record why a trial stopped; a failing write (e.g. a full disk) must not hide the error."""
    with contextlib.suppress(OSError):
        write_status(folder, state, iteration=iteration, iterations=total, **info)


def execute_trial(
    config: ExperimentConfig, index: int, run_folder: str | os.PathLike, checkpoint_every: int = 1
) -> dict[str, Any]:
    """Run (or resume, or skip if finished) trial ``index`` of ``config`` in ``run_folder``.

    Returns
    -------
    summary : dict
        ``index``, ``state`` ("completed" or "skipped") and ``resumed_from`` (iteration, or None).
    """
    folder = trial_folder(run_folder, index)
    folder.mkdir(parents=True, exist_ok=True)
    clean_temporary_files(folder)
    if _completed(folder, config):
        return {"index": index, "state": "skipped", "resumed_from": None}
    _check_not_running_elsewhere(folder)
    task = build_task(config)
    state = load_checkpoint(folder, config, index)
    resumed = None if state is None else state.iteration
    if state is None:
        state = start_trial(config, index, task)
    every = max(1, int(checkpoint_every))
    total = config.iterations
    write_status(folder, "running", iteration=state.iteration, iterations=total)
    beat = time.monotonic()
    try:
        with sigterm_raises(), single_threaded():
            while not state.done:
                step(state, task)
                if state.iteration % every == 0 or state.done:
                    save_checkpoint(folder, state)
                if time.monotonic() - beat >= HEARTBEAT:
                    write_status(folder, "running", iteration=state.iteration, iterations=total)
                    beat = time.monotonic()
            result = finish(state, task)
        write_trial_result(result, folder)
    except (KeyboardInterrupt, TrialInterrupted) as err:
        _final_status(folder, "interrupted", state.iteration, total, reason=repr(err))
        raise
    except BaseException:
        _final_status(folder, "failed", state.iteration, total, traceback=traceback.format_exc())
        raise
    write_status(folder, "completed", iteration=state.iteration, iterations=total)
    (folder / CHECKPOINT).unlink(missing_ok=True)
    return {"index": index, "state": "completed", "resumed_from": resumed}


def prepare_run_folder(folder: str | os.PathLike, config: ExperimentConfig, restart: bool) -> None:
    """Create ``folder`` for ``config``: refuse one of another configuration (unless ``restart``,
    which discards its trials and figures), clean stray temporary files, write ``run.json``."""
    folder = Path(folder)
    info_path = folder / RUN_JSON
    if info_path.exists() and not restart:
        info = read_json(info_path)
        if info.get("trial_hash") != config.trial_hash():
            raise CheckpointMismatch(
                f"{folder} holds a run of another configuration (hash {info.get('trial_hash')}, "
                f"now {config.trial_hash()}); use --restart to discard it or another --out folder"
            )
    if restart and folder.exists():
        for sub in folder.glob("trial_*"):
            if sub.is_dir():
                shutil.rmtree(sub)
        shutil.rmtree(folder / "figures", ignore_errors=True)
    folder.mkdir(parents=True, exist_ok=True)
    clean_temporary_files(folder)
    write_run_info(folder, config)


@dataclass
class ExperimentOutcome:
    """What happened to the trials of one experiment."""

    folder: Path
    config: ExperimentConfig
    completed: list[int] = field(default_factory=list)
    failed: dict[int, str] = field(default_factory=dict)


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

        total = sum(config.iterations for _, config, _ in self.jobs)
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
        Default: :func:`~ladips.experiments.executor.make_executor` with ``workers``.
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
        (Ctrl-C) cancels the pending trials and re-raises ``KeyboardInterrupt``.
    """
    for config, _ in experiments:
        check_available(config)
    outcomes = []
    for config, folder in experiments:
        prepare_run_folder(folder, config, restart)
        outcomes.append(ExperimentOutcome(Path(folder), config))
    jobs = [(o.folder, o.config, i) for o in outcomes for i in range(o.config.trials)]
    own = executor is None
    if own:
        executor = make_executor(experiments[0][0].workers if workers is None else workers)
    futures = []
    try:
        with _Progress(jobs, progress):
            for folder, config, index in jobs:
                futures.append(
                    executor.submit(execute_trial, config, index, folder, checkpoint_every)
                )
            outcome_of = {o.folder: o for o in outcomes}
            for (folder, _, index), future in zip(jobs, futures, strict=True):
                outcome = outcome_of[folder]
                try:
                    future.result()
                    outcome.completed.append(index)
                except Exception as err:
                    outcome.failed[index] = f"{type(err).__name__}: {err}"
    except BaseException as err:
        for future in futures:
            cancel = getattr(future, "cancel", None)
            if cancel is not None:
                cancel()
        if isinstance(err, TrialInterrupted) and hasattr(executor, "terminate"):
            executor.terminate()  # SIGTERM reached only this process: pass it on to the workers
        raise
    finally:
        if own and hasattr(executor, "shutdown"):
            executor.shutdown(wait=True, cancel_futures=True)
    return outcomes


def run_experiment(
    config: ExperimentConfig, folder: str | os.PathLike, **kwargs: Any
) -> ExperimentOutcome:
    """Run every unfinished trial of one experiment (see :func:`run_experiments`)."""
    return run_experiments([(config, folder)], **kwargs)[0]
