"""The Ray backend: every trial a Ray task on a cluster (``--backend ray``; ``pip install 'ladips[ray]'``).

:class:`RayExecutor` follows the :class:`~ladips.experiments.executor.Executor` protocol, so the runner
does with it what it does with the local pool: it submits
:func:`~ladips.experiments.runner.execute_trial` ``(config, index, run_folder, checkpoint_every,
tensorboard, rollout_backend)`` once per unfinished trial and gathers the outcomes. What travels to a
worker is that call — the pickled :class:`~ladips.experiments.config.ExperimentConfig` (a JSON-able
dict plus its registry entries), the trial index, the run folder's path, the checkpoint interval,
whether to write TensorBoard event files and ``"ray"`` (the trial's rollout workers, if it has any,
are Ray actors); the task and the learner
are built on the worker from the configuration. The trial writes its checkpoints, its status file and
its result files into the run folder exactly as in a local worker process, so the folders, resuming
and the byte-identical ``result.npz`` are the same on both backends — and a cluster of several
machines needs the run folder on a file system every node mounts at the same path (NFS, a cluster
file system). See docs/experiments.md, "Running on a Ray cluster".

Where the cluster comes from (:class:`RayExecutor` ``address``):

* an address (``"10.0.0.5:6379"``, ``"auto"``): that cluster, started with ``ray start``;
* None (default): the running cluster Ray finds (``RAY_ADDRESS`` or one started on this machine),
  else a private cluster on this machine with ``workers`` CPUs (``ray.init(num_cpus=workers)``),
  stopped again by :meth:`RayExecutor.shutdown`.

A loopback address (``127.0.0.1``, ``localhost``) and the private cluster stay on the loopback
interface: Ray itself rewrites a loopback address to the machine's outward address, which a cluster
started with ``ray start --head --node-ip-address 127.0.0.1`` does not listen on, so the executor
asks Ray to keep it (:func:`_loopback`).

Each task asks for one CPU (``num_cpus=1``) and runs with BLAS and numba limited to one thread, like a
local worker, so a node runs as many trials at once as it has CPUs. Failures:

* a trial that raises is submitted once more (``retries``, default 1; on any node) — it resumes from
  the checkpoint the first attempt left — and then reported with the trial's own exception; its
  traceback is in the trial's ``status.json``;
* a worker process or node that dies is a system failure: Ray reschedules the task
  (``node_retries``, default 3) and the trial resumes from its last checkpoint, so only the
  iterations since then are lost;
* :meth:`RayExecutor.terminate` (Ctrl-C, SIGTERM) cancels the pending tasks and interrupts the running
  ones (Ray raises KeyboardInterrupt in them, so they mark themselves interrupted), then cancels by
  force what is still running after ``timeout`` seconds. Complete results are never touched.
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import CancelledError
from typing import Any

from threadpoolctl import threadpool_limits

from .executor import TERMINATE_TIMEOUT, single_threaded

__all__ = ["RayExecutor", "RayJob"]


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ImportError("the Ray backend needs ray: pip install 'ladips[ray]'") from None
    return ray


def _is_loopback(address: str | None) -> bool:
    """Whether ``address`` (``host:port``, ``host``) names this machine's loopback interface."""
    if not address or address == "auto":
        return False
    host = address.rsplit(":", 1)[0] if address.count(":") == 1 else address
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@contextlib.contextmanager
def _loopback(enabled: bool) -> Iterator[None]:
    """Keep Ray on the loopback interface while a driver connects or starts a local cluster.

    Ray replaces a loopback node address by the machine's outward one
    (``ray._private.services.resolve_ip_for_localhost``) unless multi-node clusters are off
    (``ray._private.ray_constants.ENABLE_RAY_CLUSTER``, what the environment variable
    ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` sets); this switches them off for the duration of
    ``ray.init`` only — once connected, Ray takes the node's address from the cluster. A Ray without
    that switch is left alone.
    """
    constants: Any = None
    if enabled:
        with contextlib.suppress(ImportError):
            import ray._private.ray_constants

            constants = ray._private.ray_constants
    if constants is None or not hasattr(constants, "ENABLE_RAY_CLUSTER"):
        yield
        return
    previous = constants.ENABLE_RAY_CLUSTER
    constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        constants.ENABLE_RAY_CLUSTER = previous


def _run_task(fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    """The body of every Ray task: ``fn(*args)`` with one BLAS and numba thread (as a local worker)."""
    threadpool_limits(limits=1)
    with single_threaded():
        return fn(*args)


class RayJob:
    """The :class:`~ladips.experiments.executor.JobFuture` of a Ray task, retried once on an error.

    ``done()`` polls the task (and, if it raised and a retry is left, submits it again);
    ``result()`` waits for it and raises the trial's own exception (not Ray's wrapper, whose text
    holds the remote traceback — that is in the trial's ``status.json``).
    """

    def __init__(self, executor: RayExecutor, fn: Callable[..., Any], args: tuple[Any, ...]):
        self._executor = executor
        self._fn, self._args = fn, args
        self._attempts = 1
        self._cancelled = False
        self._ref = executor._launch(fn, args)

    @property
    def ref(self) -> Any:
        """The current attempt's ``ray.ObjectRef``."""
        return self._ref

    @property
    def attempts(self) -> int:
        """How many times the job was submitted so far."""
        return self._attempts

    def _retry(self, err: BaseException) -> bool:
        ray = self._executor._ray
        if (
            self._cancelled
            or self._executor._stopping
            or self._attempts > self._executor.retries
            or not isinstance(err, ray.exceptions.RayTaskError)
            or not isinstance(_cause(err), Exception)
        ):
            return False
        self._attempts += 1
        self._ref = self._executor._launch(self._fn, self._args)
        return True

    def done(self) -> bool:
        ray = self._executor._ray
        ready, _ = ray.wait([self._ref], timeout=0)
        if not ready:
            return False
        try:
            ray.get(self._ref, timeout=0)
        except Exception as err:
            return not self._retry(err)
        return True

    def result(self, timeout: float | None = None) -> Any:
        ray = self._executor._ray
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                return ray.get(self._ref, timeout=left)
            except ray.exceptions.GetTimeoutError:
                raise TimeoutError(f"the trial did not finish within {timeout} s") from None
            except ray.exceptions.TaskCancelledError:
                raise CancelledError() from None
            except ray.exceptions.RayTaskError as err:
                if self._retry(err):
                    continue
                cause = _cause(err)
                if isinstance(cause, KeyboardInterrupt) or self._cancelled:
                    raise CancelledError() from None
                raise cause from None

    def cancel(self) -> bool:
        """Cancel the task: a pending one never starts, a running one gets KeyboardInterrupt (and
        marks its trial interrupted). True unless the task had finished."""
        ray = self._executor._ray
        self._cancelled = True
        ready, _ = ray.wait([self._ref], timeout=0)
        if ready:
            return False
        with contextlib.suppress(Exception):
            ray.cancel(self._ref, force=False)
        return True


def _cause(err: BaseException) -> BaseException:
    """The exception a Ray task raised (``RayTaskError.cause``), or ``err`` itself."""
    cause = getattr(err, "cause", None)
    return cause if isinstance(cause, BaseException) else err


class RayExecutor:
    """Runs each submitted job as a Ray task with one CPU (see the module's description).

    Parameters
    ----------
    workers : int
        For a private local cluster, its CPUs (0 = ``os.cpu_count()``). With an existing cluster the
        executor uses all of its CPUs and ``workers`` is only reported.
    address : str, optional
        Cluster to connect to (``"host:port"`` of the head node, ``"auto"``); default the running
        cluster Ray finds, else a private local one.
    retries : int
        Extra attempts of a job that raises (default 1).
    node_retries : int
        Extra attempts of a job whose worker or node died (Ray's ``max_retries``; default 3).
    log_to_driver : bool
        Show the workers' output in this process (off by default: it would break the progress bars;
        a failed trial's traceback is in its ``status.json``).

    Attributes
    ----------
    name : str
        ``"ray"``.
    workers : int
        CPUs of the cluster (jobs that run at once).
    address : str
        The address of the cluster the executor is connected to.
    """

    name = "ray"

    def __init__(
        self,
        workers: int = 0,
        *,
        address: str | None = None,
        retries: int = 1,
        node_retries: int = 3,
        log_to_driver: bool = False,
    ) -> None:
        for value, label in ((retries, "retries"), (node_retries, "node_retries")):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{label} must be an integer ≥ 0, got {value!r}")
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
            raise ValueError(f"workers must be an integer ≥ 0 (0 = one per core), got {workers!r}")
        if address is not None and (not isinstance(address, str) or not address.strip()):
            raise ValueError(f"address must be 'host:port' or 'auto', got {address!r}")
        ray = _import_ray()
        self._ray = ray
        self.retries = retries
        self._stopping = False
        self._jobs: list[RayJob] = []
        self._connected_here = not ray.is_initialized()
        self._private = False
        if self._connected_here:
            options = {"log_to_driver": log_to_driver, "include_dashboard": False}
            if address is not None:
                with _loopback(_is_loopback(address)):
                    ray.init(address=address, **options)
            else:
                try:
                    with _loopback(_is_loopback(os.environ.get("RAY_ADDRESS"))):
                        ray.init(address="auto", **options)
                except ConnectionError:
                    cpus = workers or os.cpu_count() or 1
                    with _loopback(True):
                        ray.init(num_cpus=cpus, _node_ip_address="127.0.0.1", **options)
                    self._private = True
        self.address = str(ray.get_runtime_context().gcs_address)
        cpus = int(ray.cluster_resources().get("CPU", 0))
        self.workers = cpus or workers or 1
        self._task = ray.remote(_run_task).options(
            num_cpus=1, max_retries=node_retries, retry_exceptions=False
        )

    def _launch(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
        return self._task.remote(fn, args)

    def submit(self, fn: Callable[..., Any], /, *args: Any) -> RayJob:
        """Run ``fn(*args)`` as a Ray task (``fn`` and ``args`` must pickle; ``fn`` must be
        importable on the workers, as ladips' own functions are where ladips is installed)."""
        if self._stopping:
            raise RuntimeError("the executor is shut down")
        job = RayJob(self, fn, args)
        self._jobs.append(job)
        return job

    def _unfinished(self) -> list[RayJob]:
        refs = [job.ref for job in self._jobs]
        if not refs:
            return []
        ready, _ = self._ray.wait(refs, num_returns=len(refs), timeout=0)
        ready_ids = {ref.hex() for ref in ready}
        return [job for job in self._jobs if job.ref.hex() not in ready_ids]

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Wait for the submitted jobs (or cancel the unfinished ones), then disconnect — and stop
        the private local cluster, if this executor started one. A cluster given by address keeps
        running; a Ray session the caller had started before is left connected."""
        if cancel_futures:
            for job in self._unfinished():
                job.cancel()
        if wait:
            for job in self._jobs:
                with contextlib.suppress(BaseException):
                    job.result()
        self._stopping = True
        self._jobs.clear()
        if self._connected_here and self._ray.is_initialized():
            self._ray.shutdown()

    def terminate(self, timeout: float = TERMINATE_TIMEOUT) -> None:
        """Interrupt the running jobs (KeyboardInterrupt in the task: the trial marks itself
        interrupted), cancel the pending ones, wait up to ``timeout`` seconds, cancel by force what
        still runs, and disconnect."""
        self._stopping = True
        unfinished = self._unfinished()
        for job in unfinished:
            job.cancel()
        refs = [job.ref for job in unfinished]
        if refs:
            self._ray.wait(refs, num_returns=len(refs), timeout=timeout)
        for job in self._unfinished():
            with contextlib.suppress(Exception):
                self._ray.cancel(job.ref, force=True)
        self._jobs.clear()
        if self._connected_here and self._ray.is_initialized():
            self._ray.shutdown()

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown(wait=True, cancel_futures=True)
