"""Rollouts per second of table tennis in MuJoCo over rollout workers, and a projection for N cores.

Run: ``python benchmarks/rollout_workers.py [--batch 50] [--repeats 5] [--slices 1 2 4]``

A batch of ``--batch`` initial-policy samples (K = 8, the paper's table tennis) is evaluated in
this process (serial, one BLAS thread) and through
:class:`~ladips.experiments.rollouts.ParallelEvaluation` with 1 and 2 local rollout workers, with
``slices_per_worker`` ∈ ``--slices``; each figure is the shortest wall time of ``--repeats``
batches after a warm-up batch (the workers build the task and load MuJoCo then; the shortest, not
the median, since other processes on the machine only ever add time). Printed:

* rollouts/s of each setting and its efficiency (rate / (workers × serial rate));
* the overhead per batch with 1 and 2 workers: the time of a batch of the contextual quadratic
  (whose rollouts cost microseconds) through the workers — sending the rows, pickling, returning;
* the cost per rollout c = T(serial) / batch, and the projection for N cores of one slice per
  worker, T(N) ≈ overhead + (largest slice) c, as rollouts/s — with the default slice alignment
  (:data:`~ladips.experiments.rollouts.ROW_ALIGNMENT` rows: at most batch / 8 slices) and with
  ``align=1`` (table tennis computes its rows one by one: any slicing gives the serial bits).
"""

from __future__ import annotations

import argparse
import inspect
import time

import numpy as np

from ladips.experiments.executor import single_threaded
from ladips.experiments.rollouts import (
    ROW_ALIGNMENT,
    ParallelEvaluation,
    RegisteredTask,
    slice_bounds,
)
from ladips.tasks import TableTennis


def _recipe() -> RegisteredTask:
    """Table tennis in MuJoCo (``simulator=`` after issue 16, ``physics=`` before)."""
    name = "simulator" if "simulator" in inspect.signature(TableTennis).parameters else "physics"
    return RegisteredTask("table-tennis", {name: "mujoco"})


def _time(evaluate, batch: tuple[np.ndarray, ...], repeats: int) -> float:
    """The shortest wall time of ``repeats`` calls after a warm-up call."""
    evaluate(*batch)  # warm-up: the task in each worker, MuJoCo's model
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        evaluate(*batch)
        times.append(time.perf_counter() - start)
    return min(times)


def _overhead(workers: int, n: int, repeats: int, backend: str = "local") -> float:
    """Seconds per batch of ``n`` rows of a task whose rollouts cost nothing, through the workers
    (``backend`` "local" or "ray")."""
    recipe = RegisteredTask("quadratic")
    task = recipe()
    rng = np.random.default_rng(0)
    batch = (task.sample_contexts(n, rng), rng.standard_normal((n, task.dim_theta)))
    with ParallelEvaluation(recipe, workers, backend=backend, local=task) as parallel:
        return _time(parallel.evaluate, batch, 10 * repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=50, help="rollouts per batch")
    parser.add_argument("--repeats", type=int, default=5, help="timed batches per setting")
    parser.add_argument("--slices", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--cores", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32])
    args = parser.parse_args()

    recipe = _recipe()
    task = recipe()
    rng = np.random.default_rng(0)
    contexts = task.sample_contexts(args.batch, rng)
    thetas, components = task.initial_policy(8, rng).sample(contexts, rng)
    batch = (contexts, thetas, components)
    with single_threaded():
        serial = _time(lambda *b: type(task).evaluate(task, *b), batch, args.repeats)
    print(f"table tennis, MuJoCo, batches of {args.batch}, shortest of {args.repeats}")
    print(f"  serial (this process)        {args.batch / serial:7.1f} rollouts/s")
    times: dict[tuple[int, int], float] = {}
    for workers in (1, 2):
        for slices in args.slices:
            with ParallelEvaluation(recipe, workers, local=task, slices_per_worker=slices) as p:
                times[workers, slices] = _time(p.evaluate, batch, args.repeats)
            rate = args.batch / times[workers, slices]
            efficiency = rate / (workers * args.batch / serial)
            print(
                f"  {workers} worker(s), {slices} slice(s) each {rate:7.1f} rollouts/s "
                f"(efficiency {efficiency:.2f})"
            )
    overheads = [_overhead(workers, args.batch, args.repeats) for workers in (1, 2)]
    overhead, cost = overheads[-1], serial / args.batch
    print(
        f"  overhead per batch, 1 | 2 workers {1e3 * overheads[0]:5.1f} | {1e3 * overheads[1]:.1f} ms"
    )
    print(f"  cost per rollout             {1e3 * cost:7.1f} ms")
    print("  projection, one slice per worker: T(N) = overhead (2 workers) + largest slice × cost")
    print(f"    cores  align={ROW_ALIGNMENT}  align=1")
    for n in args.cores:
        rates = []
        for align in (ROW_ALIGNMENT, 1):
            largest = max(b - a for a, b in slice_bounds(args.batch, n, align))
            rates.append(args.batch / (overhead + largest * cost))
        print(f"    {n:5d} {rates[0]:8.1f} {rates[1]:8.1f}")


if __name__ == "__main__":
    main()
