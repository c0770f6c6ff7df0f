"""Where trials run: anything with ``submit(fn, *args) -> future`` (the nevergrad executor protocol).

* :class:`SequentialExecutor` — in this process, one job after the other (a job runs when its result
  is first asked for);
* :class:`LocalProcessExecutor` — a pool of local worker processes (default: one per core), each with
  BLAS and numba limited to one thread so that parallel trials do not oversubscribe the cores.

A later backend (e.g. Ray) is a drop-in: an object whose ``submit`` returns something with ``done()``
and ``result()``. Results never depend on the executor: each trial seeds itself from (seed, index)
and runs single-threaded (:func:`single_threaded`).

Signals: a worker ignores SIGINT and turns SIGTERM into :class:`TrialInterrupted` inside a trial, so
the parent alone decides when to stop — on Ctrl-C or SIGTERM it calls
:meth:`LocalProcessExecutor.terminate`, which sends SIGTERM to every worker (their trials mark
themselves interrupted) and waits for them. A worker also dies with its parent, even when the parent
is killed with SIGKILL: on Linux the kernel sends it SIGTERM (``prctl(PR_SET_PDEATHSIG)``), elsewhere
a watchdog thread polls ``os.getppid()``.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, Protocol

from threadpoolctl import threadpool_limits

__all__ = [
    "Executor",
    "JobFuture",
    "LocalProcessExecutor",
    "SequentialExecutor",
    "TrialInterrupted",
    "make_executor",
    "sigterm_raises",
    "single_threaded",
]

TERMINATE_TIMEOUT = 10.0
"""Seconds :meth:`LocalProcessExecutor.terminate` gives the workers to mark their trials interrupted
before it kills them."""

WATCHDOG_PERIOD = 0.5
"""Seconds between two checks of the parent by a worker's watchdog thread (where there is no prctl)."""


class TrialInterrupted(BaseException):
    """Raised inside a trial on SIGTERM (like KeyboardInterrupt on Ctrl-C)."""


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Turn the first SIGTERM into :class:`TrialInterrupted` while the block runs (main thread only);
    later ones are ignored, so that the clean-up after the first (marking the trials interrupted,
    stopping the workers) is not cut short. SIGKILL still ends the process."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired = threading.Event()

    def handler(signum: int, frame: Any) -> None:
        if not fired.is_set():
            fired.set()
            raise TrialInterrupted(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class JobFuture(Protocol):
    """What the runner needs of a submitted job."""

    def done(self) -> bool: ...

    def result(self) -> Any: ...


class Executor(Protocol):
    """Anything that runs ``fn(*args)`` somewhere and returns a :class:`JobFuture`."""

    def submit(self, fn: Callable[..., Any], *args: Any) -> JobFuture: ...


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """Limit BLAS (threadpoolctl) and numba to one thread inside the block, restoring them after."""
    numba = sys.modules.get("numba")
    previous = numba.get_num_threads() if numba is not None else None
    with threadpool_limits(limits=1):
        if numba is not None:
            numba.set_num_threads(1)
        try:
            yield
        finally:
            if numba is not None:
                numba.set_num_threads(previous)


class _DelayedJob:
    """A job of :class:`SequentialExecutor`: runs on the first ``done()`` or ``result()``."""

    def __init__(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
        self._fn, self._args = fn, args
        self._future: Future[Any] | None = None

    def _run(self) -> Future[Any]:
        if self._future is None:
            self._future = Future()
            try:
                self._future.set_result(self._fn(*self._args))
            except Exception as err:
                self._future.set_exception(err)
        return self._future

    def done(self) -> bool:
        return self._run().done()

    def result(self) -> Any:
        return self._run().result()


class SequentialExecutor:
    """Runs jobs in the calling process, one at a time, when their result is asked for."""

    workers = 1

    def submit(self, fn: Callable[..., Any], *args: Any) -> _DelayedJob:
        """Schedule ``fn(*args)``."""
        return _DelayedJob(fn, args)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Nothing to release."""


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _kernel_kills_orphans() -> bool:
    """Ask Linux to send this process SIGTERM when its parent dies; False where that is unavailable.

    The kernel fires when the *thread* that started this process exits: the pool starts its workers
    from the thread that submits (the runner's main thread, which lives as long as the process).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int) -> None:
    """Poll the parent; once it is gone, SIGTERM this process (and exit if that does not end it)."""
    while os.getppid() == parent:
        time.sleep(WATCHDOG_PERIOD)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(TERMINATE_TIMEOUT)
    os._exit(128 + int(signal.SIGTERM))


def _die_with_parent(parent: int) -> None:
    """Make this worker end when process ``parent`` ends, however it ends (even SIGKILL)."""
    if not _kernel_kills_orphans():
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    elif os.getppid() != parent:  # the parent died before prctl: the kernel will not tell us
        os.kill(os.getpid(), signal.SIGTERM)


def _init_worker(parent: int) -> None:
    """Initialiser of a worker: one BLAS thread, signals left to the parent.

    numba's thread count is limited per trial by :func:`single_threaded` (``set_num_threads``), never
    through ``NUMBA_NUM_THREADS``: changing that variable after numba was imported makes numba's next
    compilation fail ("Cannot set NUMBA_NUM_THREADS to a different value once the threads have been
    launched") — which is what a fresh install, with no kernels cached yet, does in every worker.
    """
    threadpool_limits(limits=1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent terminates the workers
    _die_with_parent(parent)


_STOPPING = threading.Event()  # this worker was interrupted: it starts no further job


def _run_job(parent: int, fn: Callable[..., Any], *args: Any) -> Any:
    """Run ``fn(*args)`` in a worker; after an interruption, start no other job (and, if the parent
    is gone, exit: nobody is left to collect the result)."""
    if _STOPPING.is_set():
        raise TrialInterrupted("this worker was interrupted; it starts no further job")
    try:
        return fn(*args)
    except BaseException as err:
        if not isinstance(err, Exception):
            _STOPPING.set()
            if os.getppid() != parent:
                os._exit(128 + int(signal.SIGTERM))
        raise


class LocalProcessExecutor:
    """A pool of ``workers`` local processes (``spawn`` start method; default: all cores).

    Parameters
    ----------
    workers : int, optional
        Number of processes; default ``os.cpu_count()``.
    """

    def __init__(self, workers: int | None = None) -> None:
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ValueError(f"workers must be ≥ 1, got {workers}")
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(os.getpid(),),
        )

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        """Run ``fn(*args)`` in a worker process (``fn`` and ``args`` must pickle)."""
        return self._pool.submit(_run_job, os.getpid(), fn, *args)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Stop the workers."""
        self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)

    def terminate(self, timeout: float = TERMINATE_TIMEOUT) -> None:
        """Send SIGTERM to every worker (their trials mark themselves interrupted), wait up to
        ``timeout`` seconds for them to end, kill those still alive, and stop the pool."""
        # copied first: shutdown() drops the pool's table of processes
        processes = list((getattr(self._pool, "_processes", None) or {}).values())
        manager = getattr(self._pool, "_executor_manager_thread", None)
        for process in processes:
            if process.is_alive():
                process.terminate()
        # the interrupted workers start no other job (_run_job); the pool's manager thread then
        # sends them the sentinel that ends them
        self._pool.shutdown(wait=False, cancel_futures=True)
        deadline = time.monotonic() + timeout
        for process in processes:
            process.join(max(0.0, deadline - time.monotonic()))
        for process in processes:
            if process.is_alive():
                process.kill()
                process.join()
        if manager is not None:  # it reaps the workers too: wait until it is done with them
            manager.join(timeout)

    def __enter__(self) -> LocalProcessExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown(wait=True, cancel_futures=True)


def make_executor(workers: int) -> SequentialExecutor | LocalProcessExecutor:
    """``workers`` = 1: sequential in this process; 0: a process per core; n > 1: n processes."""
    if int(workers) == 1 or (int(workers) == 0 and (os.cpu_count() or 1) == 1):
        return SequentialExecutor()
    return LocalProcessExecutor(int(workers) or None)
