"""Scaling: trials over workers (reaching) and one batch over rollout workers (MuJoCo table tennis).

Run: ``python benchmarks/scaling.py [--part trials|rollouts|both] [--trials 4] [--iterations 10]
[--samples 500] [--repeats 1] [--batch 50] [--batches 5] [--cores 1 2 4 8 16 32]``

**Trials** (``--part trials``): wall time of a reduced reaching reproduction on 1 and 2 local workers
and on Ray with 2 CPUs.

The paper's three reaching configurations (HiREPS, LaDiPS α = ln 1, LaDiPS α = ln 9.9; K = 10) at a
reduced budget are run into fresh folders with :func:`ladips.experiments.run_experiments` on

* ``local 1`` — the sequential executor (one trial after the other in this process);
* ``local 2`` — the local pool with two worker processes;
* ``ray 2`` — :class:`~ladips.experiments.ray_executor.RayExecutor` on a private local Ray cluster
  with two CPUs (``ray.init(num_cpus=2)``, loopback only), started before the clock runs; its start
  is reported separately.

Reported: the wall time of each (the local pool's includes starting its processes, as a run does),
the speed-up of 2 local workers over 1, and Ray's overhead against the local pool,
``ray 2 / local 2 − 1`` (target: under 10 %). The result files of the three are checked to be
byte-identical.

**Rollout workers** (``--part rollouts``): one trial's batch of ``--batch`` table tennis rollouts in
MuJoCo (initial-policy samples, K = 8) evaluated in this process (serial, one BLAS thread) and
through :class:`~ladips.experiments.rollouts.ParallelEvaluation` with 1 and 2 rollout workers, as
local processes and as Ray actors on a two-node loopback cluster (one CPU per node, the tests'
:class:`tests.experiments.ray_cluster.Cluster`; the two actors land on the two nodes). Each figure
is the shortest of ``--batches`` batches after a warm-up batch (other processes only ever add
time). Printed per setting: rollouts/s and efficiency, rate / (workers × serial rate); the
overhead per batch of ``--batch`` rows (a task whose rollouts cost microseconds through the same
workers: sending, pickling, returning); the cost per rollout c = t_serial / batch; and the
projection for N cores, one slice per worker,

    t(N) = t_overhead + (largest slice of N) × c   (≈ t_overhead + t_serial / N),

where the largest slice follows the slice alignment (:data:`~ladips.experiments.rollouts.
ROW_ALIGNMENT` rows: a batch of 50 has at most 6 slices, so N > 6 adds nothing at that size).
The rewards of every setting are checked to equal the serial ones bit for bit.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ladips.experiments import make_executor, paper_configs, run_experiments
from ladips.experiments.executor import single_threaded
from ladips.experiments.rollouts import ROW_ALIGNMENT, ParallelEvaluation, slice_bounds

sys.path[:0] = [str(Path(__file__).parent), str(Path(__file__).parents[1])]
from rollout_workers import _overhead, _recipe, _time  # noqa: E402  (benchmarks/)


def _run(executor_of, configs, root: Path, name: str) -> tuple[float, Path]:
    folder = Path(tempfile.mkdtemp(prefix=f"{name}_", dir=root))
    executor = executor_of()
    start = time.perf_counter()
    try:
        run_experiments(
            [(config, folder / label) for label, config in configs],
            executor=executor,
            progress=False,
        )
    finally:
        executor.shutdown()
    return time.perf_counter() - start, folder


def rollout_scaling(batch_size: int, batches: int, cores: list[int]) -> None:
    """The rollout-worker figures (see the module description)."""
    import ray
    from tests.experiments.ray_cluster import Cluster

    from ladips.experiments.ray_executor import RayExecutor

    recipe = _recipe()
    task = recipe()
    rng = np.random.default_rng(0)
    contexts = task.sample_contexts(batch_size, rng)
    thetas, components = task.initial_policy(8, rng).sample(contexts, rng)
    batch = (contexts, thetas, components)
    with single_threaded():
        expected = type(task).evaluate(task, *batch).tobytes()
        serial = _time(lambda *b: type(task).evaluate(task, *b), batch, batches)
    print(f"\ntable tennis, MuJoCo, batches of {batch_size}, shortest of {batches}")
    print(f"  serial (this process)   {batch_size / serial:7.1f} rollouts/s")
    times: dict[tuple[str, int], float] = {}
    overheads: dict[tuple[str, int], float] = {}
    same = True

    def measure(backend: str) -> None:
        nonlocal same
        for workers in (1, 2):
            with ParallelEvaluation(recipe, workers, backend=backend, local=task) as parallel:
                times[backend, workers] = _time(parallel.evaluate, batch, batches)
                same &= parallel.evaluate(*batch).tobytes() == expected
            overheads[backend, workers] = _overhead(workers, batch_size, batches, backend)
            rate = batch_size / times[backend, workers]
            print(
                f"  {backend:5s} {workers} worker(s)  {rate:7.1f} rollouts/s  (efficiency "
                f"{rate / (workers * batch_size / serial):.2f}; overhead per batch of "
                f"{batch_size}: {1e3 * overheads[backend, workers]:.1f} ms)",
                flush=True,
            )

    measure("local")
    start = time.perf_counter()
    cluster = Cluster()
    try:
        with RayExecutor(address=cluster.address):
            nodes = sum(node["Alive"] for node in ray.nodes())
            print(f"  ray: {nodes} loopback nodes, started in {time.perf_counter() - start:.1f} s")
            measure("ray")
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.stop()
    cost = serial / batch_size
    print(f"  cost per rollout c = {1e3 * cost:.1f} ms; rewards equal serial bit for bit: {same}")
    print(
        "  projection, one slice per worker: t(N) = t_overhead (2 workers) + largest slice × c"
        f" (align {ROW_ALIGNMENT})"
    )
    print("    cores   local rollouts/s (speed-up)   ray rollouts/s (speed-up)")
    for n in cores:
        largest = max(b - a for a, b in slice_bounds(batch_size, n, ROW_ALIGNMENT))
        cells = []
        for backend in ("local", "ray"):
            t = overheads[backend, 2] + largest * cost
            cells.append(f"{batch_size / t:10.1f} ({serial / t:4.2f}×)")
        print(f"    {n:5d}   {cells[0]:>24s}   {cells[1]:>24s}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("trials", "rollouts", "both"), default="both")
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--samples", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--batch", type=int, default=50, help="rollouts per batch (rollouts)")
    parser.add_argument("--batches", type=int, default=5, help="timed batches per setting")
    parser.add_argument("--cores", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32])
    args = parser.parse_args()
    if args.part in ("trials", "both"):
        trial_scaling(args)
    if args.part in ("rollouts", "both"):
        rollout_scaling(args.batch, args.batches, args.cores)


def trial_scaling(args: argparse.Namespace) -> None:
    """The trial figures (see the module description)."""
    configs = paper_configs(
        "reaching", trials=args.trials, iterations=args.iterations, samples=args.samples
    )
    n = len(configs) * args.trials
    print(
        f"reduced reaching reproduction: {len(configs)} configurations × {args.trials} trials = "
        f"{n} trials × {args.iterations} iterations × {args.samples} rollouts"
    )
    import ray

    from ladips.experiments.ray_executor import RayExecutor

    start = time.perf_counter()
    ray_executor = RayExecutor(2)  # a private local cluster (or the running one)
    ray_start = time.perf_counter() - start
    print(
        f"ray: {ray_executor.workers} CPUs at {ray_executor.address}, started in {ray_start:.1f} s"
    )

    class _Reuse:
        """The Ray executor, kept connected between repeats (its start is measured above)."""

        name, workers = "ray", ray_executor.workers
        submit = ray_executor.submit
        terminate = ray_executor.terminate

        def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
            pass

    backends = {
        "local 1": lambda: make_executor("local", 1),
        "local 2": lambda: make_executor("local", 2),
        "ray 2": _Reuse,
    }
    times: dict[str, list[float]] = {name: [] for name in backends}
    folders: dict[str, Path] = {}
    with tempfile.TemporaryDirectory() as root:
        for _ in range(args.repeats):
            for name, executor_of in backends.items():
                seconds, folders[name] = _run(
                    executor_of, configs, Path(root), name.replace(" ", "")
                )
                times[name].append(seconds)
                print(f"  {name}: {seconds:.1f} s", flush=True)
        same = all(
            (folders["local 1"] / p.relative_to(folders["ray 2"])).read_bytes() == p.read_bytes()
            and (folders["local 2"] / p.relative_to(folders["ray 2"])).read_bytes()
            == p.read_bytes()
            for p in folders["ray 2"].glob("*/trial_*/result.npz")
        )
    ray_executor.shutdown()
    if ray.is_initialized():
        ray.shutdown()
    best = {name: statistics.median(t) for name, t in times.items()}
    print(f"\nmedian wall time over {args.repeats} repeat(s):")
    for name, seconds in best.items():
        print(f"  {name:8s} {seconds:7.1f} s   ({n / seconds:.2f} trials/s)")
    print(f"speed-up local 2 / local 1: {best['local 1'] / best['local 2']:.2f}×")
    print(f"speed-up ray 2 / local 1:   {best['local 1'] / best['ray 2']:.2f}×")
    print(f"Ray's overhead against the local pool: {best['ray 2'] / best['local 2'] - 1:+.1%}")
    print(f"result files byte-identical on the three: {same}")


if __name__ == "__main__":
    main()
