"""Where trials run: anything with ``submit(fn, *args) -> future`` (the nevergrad executor protocol).

* :class:`SequentialExecutor` — in this process, one job after the other (a job runs when its result
  is first asked for);
* :class:`LocalProcessExecutor` — a pool of local worker processes (default: one per core), each with
  BLAS and numba limited to one thread so that parallel trials do not oversubscribe the cores.

A later backend (e.g. Ray) is a drop-in: an object whose ``submit`` returns something with ``done()``
and ``result()``. Results never depend on the executor: each trial seeds itself from (seed, index)
and runs single-threaded (:func:`single_threaded`).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, Protocol

from threadpoolctl import threadpool_limits

__all__ = [
    "Executor",
    "JobFuture",
    "LocalProcessExecutor",
    "SequentialExecutor",
    "make_executor",
    "single_threaded",
]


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


def _init_worker() -> None:
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    threadpool_limits(limits=1)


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
        )

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        """Run ``fn(*args)`` in a worker process (``fn`` and ``args`` must pickle)."""
        return self._pool.submit(fn, *args)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Stop the workers."""
        self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)

    def terminate(self) -> None:
        """Send SIGTERM to every worker (their trials mark themselves interrupted) and stop."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in list(getattr(self._pool, "_processes", {}).values()):
            if process.is_alive():
                process.terminate()

    def __enter__(self) -> LocalProcessExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown(wait=True, cancel_futures=True)


def make_executor(workers: int) -> SequentialExecutor | LocalProcessExecutor:
    """``workers`` = 1: sequential in this process; 0: a process per core; n > 1: n processes."""
    if int(workers) == 1 or (int(workers) == 0 and (os.cpu_count() or 1) == 1):
        return SequentialExecutor()
    return LocalProcessExecutor(int(workers) or None)
