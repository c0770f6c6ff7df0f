"""One batch of rollouts over several processes or Ray actors: :class:`ParallelEvaluation`.

A task's ``evaluate(contexts, thetas, components)`` is a function of its rows, row by row
(docs/tasks.md): the reward of row i depends on row i only. :class:`ParallelEvaluation` splits every
call into contiguous slices of rows, evaluates them in rollout workers — each builds the task once,
from a picklable *recipe* (a zero-argument callable such as ``functools.partial(build_task,
config)`` or :class:`RegisteredTask`) — and concatenates the rewards in row order, so its rewards
are byte-identical to ``task.evaluate`` on the whole batch for any number of workers and slices.

Bit for bit, "row by row" needs one more condition: a task that multiplies batch matrices (the
DMP of reaching: ``(n·D, m) @ (m, 3T)``) gets a row's bits from where the row falls in the BLAS
kernel's tiles, and a row alone at a tile's edge is summed differently. Slice boundaries therefore
fall on multiples of ``align`` rows (:data:`ROW_ALIGNMENT`, a multiple of the tile heights 1, 2, 4
and 8 of the double-precision kernels) and every slice but a batch smaller than ``align`` holds at
least ``align`` rows, so each row keeps its place in the tiles of the whole batch.

Backends (:class:`RolloutWorkers`):

* ``"local"`` — worker processes of a :class:`~ladips.experiments.executor.LocalProcessExecutor`
  (``spawn``, one BLAS thread each, SIGINT left to the parent, they die with the parent); slices go
  to whichever worker is free;
* ``"ray"`` — Ray actors with one CPU each (Ray must be connected: ``ray.init`` or a
  :class:`~ladips.experiments.ray_executor.RayExecutor`; inside a trial that runs on Ray it is);
  slice j goes to actor j mod workers.

Faults:

* a worker that dies (a local process killed, a Ray actor or its node lost) is replaced and the
  slices it had not returned are evaluated again (at most ``restarts`` times per batch); the batch
  gives the same numbers;
* a task that raises in a worker: the task's own exception is raised here, with a note naming the
  slice's rows (``err.__notes__``);
* KeyboardInterrupt (Ctrl-C), :class:`~ladips.experiments.executor.TrialInterrupted` (SIGTERM) and
  :meth:`ParallelEvaluation.close` stop every worker.

A task whose ``evaluate`` draws random numbers declares it (:class:`EvaluatesRandomly`:
``random_evaluation = True`` and ``evaluate(contexts, thetas, components=None, *, seeds)``, row i's
randomness drawn from ``numpy.random.default_rng(seeds[i])`` only); the wrapper passes the rows'
seeds — the caller's ``seeds=`` or, without them, drawn from the generator given as ``rng=`` — so
that its rewards do not depend on how the batch is sliced either.

>>> from ladips.experiments.rollouts import ParallelEvaluation, RegisteredTask
>>> import numpy as np
>>> with ParallelEvaluation(RegisteredTask("quadratic"), workers=2) as task:  # doctest: +SKIP
...     contexts = task.sample_contexts(6, np.random.default_rng(0))
...     rewards = task.evaluate(contexts, np.zeros((6, 5)))
"""

from __future__ import annotations

import collections
import functools
import itertools
import os
import uuid
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from threadpoolctl import threadpool_limits

from ..policy import GaussianMixturePolicy
from ..tasks.protocol import (
    DeclaresContextBounds,
    DeclaresRewardAxis,
    DrawsFigures,
    DrawsScene,
    EvaluatesSubpolicies,
    MeasuresTestPerformance,
    ProvidesLocalExperts,
    Renders,
    ReportsSummary,
    Task,
)
from .executor import LocalProcessExecutor, single_threaded

__all__ = [
    "BACKENDS",
    "ROW_ALIGNMENT",
    "EvaluatesRandomly",
    "ParallelEvaluation",
    "RegisteredTask",
    "RolloutWorkers",
    "slice_bounds",
]

BACKENDS = ("local", "ray")
"""Where rollout workers run."""

ROW_ALIGNMENT = 8
"""Slice boundaries fall on multiples of this many rows (see the module description)."""

CACHED_TASKS = 4
"""Tasks a rollout worker keeps built (one per :class:`ParallelEvaluation` that used it lately)."""

_SEED_HIGH = 2**63
"""Row seeds of a random task are drawn from [0, 2^63)."""

_OPTIONAL_PROTOCOLS = (
    EvaluatesSubpolicies,
    DrawsScene,
    ReportsSummary,
    DeclaresRewardAxis,
    Renders,
    DrawsFigures,
    DeclaresContextBounds,
    MeasuresTestPerformance,
    ProvidesLocalExperts,
)


@runtime_checkable
class EvaluatesRandomly(Protocol):
    """A task whose ``evaluate`` draws random numbers (``random_evaluation = True``).

    Its ``evaluate(contexts, thetas, components=None, *, seeds)`` takes ``seeds`` (n,) int64 and
    draws row i's random numbers from ``numpy.random.default_rng(seeds[i])`` only, so that a row's
    reward is a function of (row, seed) whatever batch it is evaluated in.
    """

    random_evaluation: bool


def _protocol_members(protocol: type) -> list[str]:
    names = [n for n in vars(protocol) if not n.startswith("_")]
    return names + list(getattr(protocol, "__annotations__", {}))


_DELEGATED = tuple(dict.fromkeys(n for p in _OPTIONAL_PROTOCOLS for n in _protocol_members(p)))
"""The members of the optional task protocols (:mod:`ladips.tasks.protocol`) that a
:class:`ParallelEvaluation` takes from its local task when the task has them."""


@dataclass(frozen=True)
class RegisteredTask:
    """A picklable recipe: the task registered (or importable) as ``name``, built with ``options``.

    >>> RegisteredTask("quadratic", {"dim_theta": 3})().dim_theta
    3
    """

    name: str
    options: Mapping[str, Any] = field(default_factory=dict)

    def __call__(self) -> Task:
        from .registry import TASKS

        task = TASKS.resolve(self.name).load()(**self.options)
        if not isinstance(task, Task):
            raise TypeError(f"task {self.name!r} is not a ladips task (ladips.tasks.protocol.Task)")
        return task


def slice_bounds(n: int, slices: int, align: int = 1) -> list[tuple[int, int]]:
    """Contiguous ``(start, stop)`` row ranges covering ``range(n)``: at most ``slices`` of them,
    every boundary a multiple of ``align`` and every range at least ``align`` rows long (the rows
    beyond the last multiple join the last range); sizes in units of ``align`` differ by at most
    one, larger ones first.

    >>> slice_bounds(50, 2, align=8)
    [(0, 24), (24, 50)]
    """
    units = max(1, int(n) // int(align))
    count = max(1, min(units, int(slices)))
    sizes = [units // count + (i < units % count) for i in range(count)]
    edges = [0, *(int(align) * e for e in itertools.accumulate(sizes))]
    edges[-1] = int(n)
    return [(a, b) for a, b in itertools.pairwise(edges) if b > a]


# ------------------------------------------------------------------------------ in the workers


class _SliceRunner:
    """What runs in a rollout worker: builds each recipe's task once, evaluates slices with it."""

    def __init__(self) -> None:
        threadpool_limits(limits=1)
        self._tasks: collections.OrderedDict[str, Task] = collections.OrderedDict()

    def _task(self, token: str, recipe: Callable[[], Task]) -> Task:
        if token not in self._tasks:
            with single_threaded():
                self._tasks[token] = recipe()
            while len(self._tasks) > CACHED_TASKS:
                self._tasks.popitem(last=False)
        self._tasks.move_to_end(token)
        return self._tasks[token]

    def run(
        self, token: str, recipe: Callable[[], Task], method: str, rows: _Rows
    ) -> np.ndarray | tuple[np.ndarray, dict[str, np.ndarray]]:
        """``task.<method>`` (``evaluate`` or ``evaluate_details``) of one slice."""
        task = self._task(token, recipe)
        extra = {} if rows.seeds is None else {"seeds": rows.seeds}
        with single_threaded():
            result: Any = getattr(task, method)(
                rows.contexts, rows.thetas, rows.components, **extra
            )
        return result

    def pid(self) -> int:
        """This worker's process id."""
        return os.getpid()


_RUNNER: _SliceRunner | None = None


def _run_local_slice(
    token: str, recipe: Callable[[], Task], method: str, rows: _Rows
) -> np.ndarray | tuple[np.ndarray, dict[str, np.ndarray]]:
    """A slice in a local worker process (its :class:`_SliceRunner` made on first use)."""
    global _RUNNER
    if _RUNNER is None:
        _RUNNER = _SliceRunner()
    return _RUNNER.run(token, recipe, method, rows)


@dataclass(frozen=True)
class _Rows:
    """The rows of one slice (what travels to a worker)."""

    contexts: np.ndarray
    thetas: np.ndarray
    components: np.ndarray | None
    seeds: np.ndarray | None
    start: int = 0
    total: int = 0

    def part(self, start: int, stop: int) -> _Rows:
        """Rows ``start:stop`` (copies, so that only they travel)."""

        def cut(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else np.ascontiguousarray(a[start:stop])

        contexts, thetas = cut(self.contexts), cut(self.thetas)
        assert contexts is not None and thetas is not None
        return _Rows(
            contexts, thetas, cut(self.components), cut(self.seeds), start, len(self.thetas)
        )


# ------------------------------------------------------------------------------ the workers


class _SliceFailed(Exception):
    """The task raised ``error`` on part ``index`` of a batch."""

    def __init__(self, index: int, error: Exception) -> None:
        super().__init__(index, error)
        self.index, self.error = index, error


class RolloutWorkers:
    """``workers`` rollout workers, local processes or Ray actors, shared by any number of
    :class:`ParallelEvaluation` (each worker keeps the last :data:`CACHED_TASKS` tasks built).

    Parameters
    ----------
    workers : int
        Number of worker processes (local) or actors (Ray), ≥ 1.
    backend : {"local", "ray"}
    restarts : int
        How many times a batch may replace dead workers before it gives up (RuntimeError).
    ray_cpus : float
        CPUs each Ray actor reserves (default 1). Actors are spread over the nodes
        (``scheduling_strategy="SPREAD"``). A trial that runs as a Ray task lends its own CPU to
        its actors while it waits for them (Ray frees the CPU of a task blocked in ``ray.get``):
        the runner runs at most CPUs // workers such trials at a time
        (:func:`~ladips.experiments.runner.share_cores`).
    """

    def __init__(
        self, workers: int, backend: str = "local", *, restarts: int = 3, ray_cpus: float = 1.0
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer ≥ 1, got {workers!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        if isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 0:
            raise ValueError(f"restarts must be an integer ≥ 0, got {restarts!r}")
        if isinstance(ray_cpus, bool) or not isinstance(ray_cpus, int | float) or ray_cpus <= 0:
            raise ValueError(f"ray_cpus must be > 0, got {ray_cpus!r}")
        self.workers, self.backend, self.restarts = workers, backend, restarts
        self._backend: _LocalBackend | _RayBackend = (
            _LocalBackend(workers) if backend == "local" else _RayBackend(workers, ray_cpus)
        )

    @property
    def pids(self) -> frozenset[int]:
        """Process ids of the workers: those the current local pool started so far, or the Ray
        actors' (which must be alive)."""
        return self._backend.pids()

    def run(
        self, token: str, recipe: Callable[[], Task], method: str, parts: Sequence[_Rows]
    ) -> list[Any]:
        """``task.<method>`` of every part, in order; dead workers replaced (see the class)."""
        results: dict[int, Any] = {}
        try:
            for attempt in range(self.restarts + 1):
                todo = [j for j in range(len(parts)) if j not in results]
                results.update(self._backend.run(token, recipe, method, parts, todo))
                if len(results) == len(parts):
                    return [results[j] for j in range(len(parts))]
                if attempt < self.restarts:
                    self._backend.replace_dead()
        except _SliceFailed as failed:
            rows = parts[failed.index]
            failed.error.add_note(
                f"in the rollout slice of rows {rows.start}:{rows.start + len(rows.thetas)} "
                f"(of {rows.total}), evaluated by a {self.backend} rollout worker"
            )
            raise failed.error  # noqa: B904 -- keeps the worker's traceback (its __cause__)
        except BaseException as err:  # Ctrl-C, SIGTERM: stop every worker at once
            if not isinstance(err, Exception):
                self.close(force=True)
            raise
        raise RuntimeError(
            f"rollout workers died {self.restarts + 1} times during one batch; giving up"
        )

    def close(self, *, force: bool = False) -> None:
        """Stop the workers (``force``: at once, interrupting running slices)."""
        self._backend.close(force)

    def __enter__(self) -> RolloutWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close(force=exc[0] is not None)


_WAKE_SECONDS = 0.2
"""Longest wait on a slice's result between two looks at pending signals (:func:`_result`)."""


def _result(future: Future[Any]) -> Any:
    """``future.result()``, waking every :data:`_WAKE_SECONDS`: a Ctrl-C or SIGTERM that the
    kernel hands to another thread of the process then reaches the main thread's handler within
    that time instead of when the slice ends."""
    while True:
        try:
            return future.result(timeout=_WAKE_SECONDS)
        except TimeoutError:
            continue


class _LocalBackend:
    """Worker processes of a :class:`LocalProcessExecutor`; a dead one breaks the pool, which is
    then replaced as a whole (every worker rebuilds its task on its first slice)."""

    def __init__(self, workers: int) -> None:
        self._workers = workers
        self._pool = LocalProcessExecutor(workers)

    def pids(self) -> frozenset[int]:
        return self._pool.pids

    def run(
        self,
        token: str,
        recipe: Callable[[], Task],
        method: str,
        parts: Sequence[_Rows],
        todo: Sequence[int],
    ) -> dict[int, Any]:
        futures: dict[int, Future[Any]] = {}
        for j in todo:
            try:
                futures[j] = self._pool.submit(_run_local_slice, token, recipe, method, parts[j])
            except BrokenProcessPool:  # a worker died since the last batch: replaced by the caller
                break
        done: dict[int, Any] = {}
        for j, future in futures.items():
            try:
                done[j] = _result(future)
            except BrokenProcessPool:
                continue
            except Exception as err:
                for other in futures.values():
                    other.cancel()
                raise _SliceFailed(j, err) from None
        return done

    def replace_dead(self) -> None:
        self._pool.terminate(timeout=1.0)
        self._pool = LocalProcessExecutor(self._workers)

    def close(self, force: bool) -> None:
        if force:
            self._pool.terminate(timeout=1.0)
        else:
            self._pool.shutdown(wait=True, cancel_futures=True)


class _RayBackend:
    """One Ray actor (one CPU) per worker; a dead actor is replaced by a new one."""

    def __init__(self, workers: int, cpus: float) -> None:
        try:
            import ray
        except ImportError:
            raise ImportError(
                "rollout workers on Ray need ray: pip install 'ladips[ray]'"
            ) from None
        if not ray.is_initialized():
            raise RuntimeError(
                "backend='ray': connect to a Ray cluster first (ray.init(address=...) or a "
                "RayExecutor); inside a trial that runs on Ray it is connected"
            )
        self._ray = ray
        self._actor_class: Any = ray.remote(num_cpus=cpus, scheduling_strategy="SPREAD")(
            _SliceRunner
        )
        self._actors: list[Any] = [self._actor_class.remote() for _ in range(workers)]

    def pids(self) -> frozenset[int]:
        return frozenset(self._ray.get([a.pid.remote() for a in self._actors]))

    def run(
        self,
        token: str,
        recipe: Callable[[], Task],
        method: str,
        parts: Sequence[_Rows],
        todo: Sequence[int],
    ) -> dict[int, Any]:
        ray = self._ray
        refs = {
            j: self._actors[j % len(self._actors)].run.remote(token, recipe, method, parts[j])
            for j in todo
        }
        done: dict[int, Any] = {}
        for j, ref in refs.items():
            try:
                done[j] = ray.get(ref)
            except ray.exceptions.RayActorError:
                continue
            except ray.exceptions.RayTaskError as err:
                cause = getattr(err, "cause", None)
                raise _SliceFailed(j, cause if isinstance(cause, Exception) else err) from None
        return done

    def replace_dead(self) -> None:
        ray = self._ray
        for i, actor in enumerate(self._actors):
            try:
                ray.get(actor.pid.remote(), timeout=30)
            except (ray.exceptions.RayActorError, ray.exceptions.GetTimeoutError):
                self._actors[i] = self._actor_class.remote()

    def close(self, force: bool) -> None:
        for actor in self._actors:
            self._ray.kill(actor)
        self._actors = []


# ------------------------------------------------------------------------------ the task


def _concatenate(parts: Sequence[np.ndarray]) -> np.ndarray:
    return np.concatenate([np.asarray(p) for p in parts], axis=0)


def _concatenate_details(
    parts: Sequence[Mapping[str, np.ndarray]], sizes: Sequence[int]
) -> dict[str, np.ndarray]:
    """Per key: the slices' arrays concatenated along the rows when each has its slice's rows as
    first axis; otherwise (a grid shared by all rows, e.g. ``times``) the one value, which every
    slice must give alike."""
    out: dict[str, np.ndarray] = {}
    for key in parts[0]:
        values = [np.asarray(part[key]) for part in parts]
        if all(v.ndim > 0 and v.shape[0] == m for v, m in zip(values, sizes, strict=True)):
            out[key] = np.concatenate(values, axis=0)
        elif all(np.array_equal(v, values[0], equal_nan=v.dtype.kind in "fc") for v in values):
            out[key] = values[0]
        else:
            raise ValueError(
                f"evaluate_details: {key!r} is neither per row nor the same in every slice"
            )
    return out


class ParallelEvaluation:
    """A task whose ``evaluate`` runs in rollout workers, slice by slice (see the module).

    It has the :class:`~ladips.tasks.protocol.Task` protocol — ``dim_context``, ``dim_theta``,
    ``sample_contexts`` and ``initial_policy`` are the local task's — and every optional protocol
    of :mod:`ladips.tasks.protocol` that the local task has (its own methods, bound to it). The
    local task's ``evaluate`` (and ``evaluate_details``) are routed through the workers while the
    wrapper is open, so that its own methods (``evaluate_subpolicies``, ``scene``) evaluate in
    parallel too; a call with further arguments (``paths=True``) stays in this process.
    :meth:`close` restores them.

    Parameters
    ----------
    recipe : callable
        Picklable, no arguments, returns the task (``functools.partial(build_task, config)``,
        :class:`RegisteredTask`); called once in each worker and, unless ``local`` is given, here.
    workers : int or RolloutWorkers
        Number of rollout workers to start (closed with this object), or workers to share (left
        open).
    backend : {"local", "ray"}
        Where started workers run (ignored for shared ``workers``).
    local : Task, optional
        The task built here (default ``recipe()``); it must equal what the recipe builds.
    slices_per_worker : int
        Slices per worker and batch: at most ``workers × slices_per_worker`` contiguous slices
        (:func:`slice_bounds`), handed to whichever worker is free (local backend). Two (default):
        a worker that a slow core or costly rollouts hold up gets less of the batch, for about
        3 ms per extra slice (``benchmarks/rollout_workers.py``).
    align : int
        Slice boundaries on multiples of ``align`` rows (:data:`ROW_ALIGNMENT`; 1 for a task whose
        rows are computed one by one).
    rng : numpy.random.Generator, optional
        For a task that evaluates randomly (:class:`EvaluatesRandomly`): the generator the rows'
        seeds are drawn from when ``evaluate`` is not given ``seeds`` (required for such a task).
    restarts : int
        Dead-worker replacements allowed per batch (for started workers).
    """

    def __init__(
        self,
        recipe: Callable[[], Task],
        workers: int | RolloutWorkers = 2,
        *,
        backend: str = "local",
        local: Task | None = None,
        slices_per_worker: int = 2,
        align: int = ROW_ALIGNMENT,
        rng: np.random.Generator | None = None,
        restarts: int = 3,
    ) -> None:
        if not callable(recipe):
            raise ValueError(f"recipe must be a callable that builds the task, got {recipe!r}")
        for value, label in ((slices_per_worker, "slices_per_worker"), (align, "align")):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{label} must be an integer ≥ 1, got {value!r}")
        task = recipe() if local is None else local
        if not isinstance(task, Task):
            raise ValueError(f"{type(task).__qualname__} is not a ladips task (Task protocol)")
        self.random = isinstance(task, EvaluatesRandomly) and bool(task.random_evaluation)
        if self.random and not isinstance(rng, np.random.Generator):
            raise ValueError(
                f"{type(task).__qualname__} evaluates randomly (random_evaluation = True): "
                "give rng, a numpy.random.Generator for its rows' seeds"
            )
        self.recipe, self.local, self.rng = recipe, task, rng
        self.slices_per_worker, self.align = slices_per_worker, align
        self._owned = not isinstance(workers, RolloutWorkers)
        self.workers = (
            RolloutWorkers(workers, backend, restarts=restarts)
            if not isinstance(workers, RolloutWorkers)
            else workers
        )
        self._token = uuid.uuid4().hex
        self._closed = False
        self._expose_protocols()
        self._route(True)

    # ------------------------------------------------------------------ the Task protocol

    @property
    def dim_context(self) -> int:
        """The local task's dx."""
        return int(self.local.dim_context)

    @property
    def dim_theta(self) -> int:
        """The local task's dθ."""
        return int(self.local.dim_theta)

    def sample_contexts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """The local task's contexts."""
        return self.local.sample_contexts(n, rng)

    def initial_policy(self, K: int, rng: np.random.Generator) -> GaussianMixturePolicy:
        """The local task's initial policy."""
        return self.local.initial_policy(K, rng)

    def evaluate(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None = None,
        *,
        seeds: np.ndarray | None = None,
    ) -> np.ndarray:
        """The task's rewards (n,), evaluated slice by slice in the workers, in row order.

        ``seeds`` (n,) int: the rows' seeds of a random task (default: drawn from ``rng``).
        """
        parts = self._parts(contexts, thetas, components, seeds)
        if not parts:
            return np.asarray(self._original("evaluate")(contexts, thetas, components))
        return _concatenate(self.workers.run(self._token, self.recipe, "evaluate", parts))

    def _evaluate_details(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None = None,
        *,
        seeds: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The task's ``evaluate_details`` (rewards (n,), details), slice by slice."""
        parts = self._parts(contexts, thetas, components, seeds)
        if not parts:
            return self._original("evaluate_details")(contexts, thetas, components)
        results = self.workers.run(self._token, self.recipe, "evaluate_details", parts)
        rewards = _concatenate([r for r, _ in results])
        sizes = [len(p.thetas) for p in parts]
        return rewards, _concatenate_details([d for _, d in results], sizes)

    # ------------------------------------------------------------------ slicing

    def _parts(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None,
        seeds: np.ndarray | None,
    ) -> list[_Rows]:
        if self._closed:
            raise RuntimeError("this ParallelEvaluation is closed")
        thetas = np.asarray(thetas)
        n = thetas.shape[0] if thetas.ndim else 0
        seeds = self._seeds(n, seeds)
        comp = None if components is None else np.asarray(components)
        rows = _Rows(np.asarray(contexts), thetas, comp, seeds)
        slices = self.workers.workers * self.slices_per_worker
        return [rows.part(a, b) for a, b in slice_bounds(n, slices, self.align)] if n else []

    def _seeds(self, n: int, seeds: np.ndarray | None) -> np.ndarray | None:
        if not self.random:
            if seeds is not None:
                raise ValueError(
                    f"seeds: {type(self.local).__qualname__} evaluates deterministically"
                )
            return None
        if seeds is None:
            assert self.rng is not None  # checked by the constructor
            return self.rng.integers(0, _SEED_HIGH, size=n, dtype=np.int64)
        seeds = np.asarray(seeds)
        if seeds.shape != (n,) or seeds.dtype.kind not in "iu":
            raise ValueError(
                f"seeds must be integers of shape ({n},), got {seeds.dtype} {seeds.shape}"
            )
        return seeds

    # ------------------------------------------------------------------ the local task

    def _expose_protocols(self) -> None:
        """Put the local task's optional-protocol members on this object (in its ``__dict__``, so
        that ``isinstance`` against the runtime-checkable protocols sees them on every Python)."""
        for name in _DELEGATED:
            if hasattr(self.local, name):
                setattr(self, name, getattr(self.local, name))
        if hasattr(self.local, "evaluate_details"):
            self.evaluate_details = self._evaluate_details

    def _original(self, method: str) -> Callable[..., Any]:
        """The local task's own ``method`` (not the routed one)."""
        return functools.partial(getattr(type(self.local), method), self.local)

    def _route(self, on: bool) -> None:
        """Route the local task's ``evaluate`` / ``evaluate_details`` through the workers (on) or
        give it back its own (off)."""
        for method, parallel in (
            ("evaluate", self.evaluate),
            ("evaluate_details", self._evaluate_details),
        ):
            if not hasattr(type(self.local), method):
                continue
            if on:
                setattr(self.local, method, _routed(self._original(method), parallel))
            else:
                vars(self.local).pop(method, None)

    # ------------------------------------------------------------------ life cycle

    def close(self, *, force: bool = False) -> None:
        """Stop the workers started by this object (``force``: at once) and give the local task
        back its own ``evaluate``. Shared workers stay open."""
        if self._closed:
            return
        self._closed = True
        self._route(False)
        if self._owned:
            self.workers.close(force=force)

    def __enter__(self) -> ParallelEvaluation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close(force=exc[0] is not None)

    def __repr__(self) -> str:
        return (
            f"ParallelEvaluation({type(self.local).__qualname__}, workers={self.workers.workers}, "
            f"backend={self.workers.backend!r})"
        )


def _routed(original: Callable[..., Any], parallel: Callable[..., Any]) -> Callable[..., Any]:
    """``parallel(contexts, thetas, components)``; a call with any further argument goes to
    ``original`` (in this process)."""

    @functools.wraps(original)
    def evaluate(
        contexts: Any, thetas: Any, components: Any = None, *args: Any, **kwargs: Any
    ) -> Any:
        if args or kwargs:
            return original(contexts, thetas, components, *args, **kwargs)
        return parallel(contexts, thetas, components)

    return evaluate
