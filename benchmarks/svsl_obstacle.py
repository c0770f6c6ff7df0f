"""SVSL on the planar obstacle reacher: test reward, success, K and time over a run, per seed.

    python benchmarks/svsl_obstacle.py                      # 5 seeds, 27 additions × 250 iterations
    python benchmarks/svsl_obstacle.py --additions 20 --iterations 350 --set start_candidates=0 beta=1
                                                            # the authors' settings
    python benchmarks/svsl_obstacle.py --seeds 1 --additions 3 --iterations 100   # a short run
    python benchmarks/svsl_obstacle.py --set start_candidates=1000   # any other SVSLParams field
    python benchmarks/svsl_obstacle.py --update-times       # update time per phase beside LaDiPS

One seed after another in this process, BLAS on one thread (run it under ``taskset -c N`` to keep
it on one core). A run is SVSL with the settings the task ``obstacle`` is registered with
(``SVSLParams()`` — the authors' but for ``start_candidates``, docs/algorithms.md §11.6.1 — and
β = 0.2 instead of their 1; ``--set beta=1 start_candidates=0`` gives the authors') but for the
number of component additions
(``--additions``, default 27) and the iterations per component (``--iterations``, default 250, the
authors' code's own default; the authors' reacher script has 350, and 20 additions × 350 is the
budget of issue 17's comparison of the authors' code, about 760k rollouts; 27 × 250 fits the same
budget). ``--set NAME=VALUE`` overrides other fields. Every ``--test-every`` iterations and at the
end the policy plays 1,000 targets uniform in the box (``PlanarObstacle.test_performance``; test
rollouts are not counted; the final test draws from its own stream, so its targets do not depend on
``--test-every``). The bar of issue 17: at ≤ 800k rollouts, median over 5 seeds, success
≥ 25 % and mean test reward ≥ −1.1, in at most 90 s on one core for the whole run (process time is
printed beside wall time: on a shared machine it is the one that measures the run).

``--update-times`` times each SVSL step (the buffer weights, a context step, an expert step, a
weight step) and an iteration's ``tell`` of each phase, on the data sizes of a run, beside a LaDiPS
update on a batch of the same size (N_buf samples per component, K components).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import time

import numpy as np
from threadpoolctl import threadpool_limits

from ladips.experiments import TASKS
from ladips.learners import LaDiPS
from ladips.learners.base import Batch
from ladips.learners.curriculum import ComponentVersion
from ladips.learners.svsl import SVSL, sample_sizes
from ladips.tasks.obstacle import PlanarObstacle
from ladips.tasks.obstacle_draw import draw_policy


def machine() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if "model name" in line)
    except (OSError, StopIteration):
        pass
    return (
        f"{cpu}, {os.cpu_count()} logical cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )


def run(
    seed: int,
    additions: int,
    iterations: int,
    test_every: int,
    save: str | None = None,
    weight_iterations: int = 100,
    overrides: dict[str, float] | None = None,
) -> dict[str, float]:
    """One SVSL run; prints a line per test; saves the final model and its figure in ``save`` (a
    directory)."""
    task = PlanarObstacle()
    rng = np.random.default_rng(seed)
    curve_rng = np.random.default_rng([seed, 2])  # the tests along the run
    learner = SVSL(
        task.initial_local_experts(1, rng),
        start=task.component_start,
        n_additions=additions,
        iterations_per_component=iterations,
        weight_iterations=weight_iterations,
        **(overrides or {}),
    )
    rollouts, wall0, cpu0 = 0, time.perf_counter(), time.process_time()
    update_cpu = 0.0
    while not learner.done:
        contexts, thetas = learner.ask(rng)
        rewards = task.evaluate(contexts, thetas)
        t = time.process_time()
        metrics = learner.tell(contexts, thetas, rewards)
        update_cpu += time.process_time() - t
        rollouts += metrics["n_rollouts"]
        i = metrics["iteration"]
        if (i + 1) % test_every == 0 or learner.done:
            # the final test on its own stream: the same targets whatever --test-every is
            test_rng = np.random.default_rng([seed, 1]) if learner.done else curve_rng
            perf = task.test_performance(learner.policy, test_rng)
            print(
                f"  seed {seed} it {i + 1:5d} {metrics['phase']:10s} K {metrics['K']:2d} "
                f"rollouts {rollouts:7d} test reward {perf['reward']:8.3f} success "
                f"{100 * perf['success']:5.1f} % collision {100 * perf['collision']:5.1f} % "
                f"wall {time.perf_counter() - wall0:6.1f} s cpu {time.process_time() - cpu0:6.1f} s",
                flush=True,
            )
    if save:
        os.makedirs(save, exist_ok=True)
        learner.policy.save(os.path.join(save, f"svsl_obstacle_seed{seed}.npz"))
        draw_policy(
            task,
            learner.policy,
            os.path.join(save, f"svsl_obstacle_seed{seed}.png"),
            np.random.default_rng([seed, 3]),
            title=f"SVSL, seed {seed}, {rollouts:,} rollouts",
        )
    return {
        "reward": perf["reward"],
        "success": perf["success"],
        "K": learner.policy.n_components,
        "rollouts": rollouts,
        "wall": time.perf_counter() - wall0,
        "cpu": time.process_time() - cpu0,
        "update_cpu": update_cpu,
    }


def _time(fn, repeat: int = 20) -> float:
    fn()
    t = time.process_time()
    for _ in range(repeat):
        fn()
    return 1000 * (time.process_time() - t) / repeat


def _tell_time(learner: SVSL, task: PlanarObstacle, rng: np.random.Generator, fine: bool) -> float:
    """ms of one ``tell`` (the update alone: ask and the task's rewards are not timed)."""
    total, repeat = 0.0, 5 if fine else 40
    for k in range(repeat + 1):
        if fine:  # the next multiple of fine_tune_every: every component is updated
            learner.iteration = 50 * (learner.iteration // 50 + 1)
        c, t = learner.ask(rng)
        r = task.evaluate(c, t)
        start = time.process_time()
        learner.tell(c, t, r)
        if k:  # the first call warms up
            total += time.process_time() - start
    return 1000 * total / repeat


def _svsl_times(task: PlanarObstacle, K: int, rng: np.random.Generator) -> dict[str, float]:
    """ms of SVSL's steps and iterations with K components whose buffers are full (class docs)."""
    learner = SVSL(
        task.initial_local_experts(K, rng),
        n_additions=0,
        iterations_per_component=10**6,
        weight_iterations=2,
    )
    c, t = learner.ask(rng)  # iteration 0 fine-tunes: every buffer is filled
    learner.tell(c, t, task.evaluate(c, t))
    c, t = learner.ask(rng)  # a second draw: every buffer holds two versions
    learner.tell(c, t, task.evaluate(c, t))
    policy, trained = learner.policy, np.ones(K, dtype=bool)
    importance = [learner.importance(o) for o in range(K)]
    densities = learner._densities(policy, trained)
    mean, cov, context, _ = learner._context_steps(policy, trained, densities, importance)
    n_new = sample_sizes(task.dim_context, task.dim_theta, learner.params)[1]
    version = ComponentVersion.of(policy, 0)
    buffer = learner._buffers[0]

    def reuse() -> None:  # the bookkeeping of one iteration of one component, on a copy
        copy = dataclasses.replace(buffer)
        copy.push(c[:n_new], t[:n_new], np.zeros(n_new), learner.n_buffer, version)
        copy.importance()

    out = {
        "reuse": _time(reuse, 50),
        "context": _time(lambda: learner._context_steps(policy, trained, densities, importance), 10)
        / K,
        "expert": _time(
            lambda: learner._expert_steps(
                policy, trained, densities, (mean, cov, context["context_failed"]), importance
            ),
            10,
        )
        / K,
    }
    learner._newest = np.array([K - 1])  # as after an addition: the last component trains alone
    out["newest"] = _tell_time(learner, task, rng, fine=False)
    out["fine"] = _tell_time(learner, task, rng, fine=True)
    learner.iteration = learner.n_component_iterations  # the weight phase: fresh buffers
    c, t = learner.ask(rng)
    learner.tell(c, t, task.evaluate(c, t))
    out["weight"] = _time(learner._weight_step, 20)
    return out


def _ladips_time(task: PlanarObstacle, K: int, n: int, rng: np.random.Generator) -> float:
    """ms of a LaDiPS update (K components, n samples of the task) from the same batch."""
    policy = task.initial_policy(K, rng)
    x = task.sample_contexts(n, rng)
    th, _ = policy.sample(x, rng)
    learner = LaDiPS(policy, xi=0.5, epsilon=0.5)
    batch = Batch(x, th, task.evaluate(x, th), np.ones(n))
    with threadpool_limits(1, user_api="blas"):
        return _time(lambda: learner.update(batch), 5)


def update_times(seed: int = 0) -> None:
    """ms (process time) per SVSL step and iteration beside a LaDiPS update of the same size.

    Columns: the reuse bookkeeping of one component's iteration (its version, the pushed samples'
    densities, the balance-heuristic weights); one component's context step and expert
    step (with its auxiliaries); the ``tell`` of an iteration of the components phase that updates
    the newest component only and of one that fine-tunes all K; a weight step of the weights
    phase; a LaDiPS update with K components on the N_buf K samples of a fine-tuning iteration.
    """
    task = PlanarObstacle()
    n_buffer = SVSL(
        task.initial_local_experts(1, np.random.default_rng(seed)), n_additions=0
    ).n_buffer
    print(
        f"ms per operation, process time; N_buf = {n_buffer} samples per component\n"
        " K |   reuse  context step  expert step | components phase: newest  all K (fine-tune)"
        " | weights phase: step | LaDiPS update (N_buf K samples)"
    )
    for K in (1, 5, 10, 20):
        rng = np.random.default_rng(seed)
        ms = _svsl_times(task, K, rng)
        ladips_ms = _ladips_time(task, K, n_buffer * K, rng)
        print(
            f"{K:2d} | {ms['reuse']:7.3f} {ms['context']:13.3f} {ms['expert']:12.3f} | "
            f"{ms['newest']:24.2f} {ms['fine']:18.2f} | {ms['weight']:19.2f} | {ladips_ms:31.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--additions", type=int, default=27)
    parser.add_argument("--iterations", type=int, default=250, help="iterations per component")
    parser.add_argument("--test-every", type=int, default=2000)
    parser.add_argument("--weight-iterations", type=int, default=100)
    parser.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="NAME=VALUE",
        help="other SVSLParams fields, e.g. --set start_candidates=100 beta=2",
    )
    parser.add_argument("--update-times", action="store_true")
    parser.add_argument(
        "--save",
        help="directory for the final models and their figures (svsl_obstacle_seed<N>.npz, .png)",
    )
    args = parser.parse_args()
    threadpool_limits(1, user_api="blas")
    print("machine:", machine())
    if args.update_times:
        update_times()
        return
    # the task's registered SVSL settings (beta; the schedule comes from --additions/--iterations)
    registered = dict(TASKS["obstacle"].params["svsl"])
    for key in ("n_additions", "iterations_per_component"):
        registered.pop(key, None)
    given = {k: float(v) for k, v in (item.split("=", 1) for item in args.set)}
    overrides = {**registered, **given}
    print("overrides of SVSLParams():", overrides or "none")
    results = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        res = run(
            seed,
            args.additions,
            args.iterations,
            args.test_every,
            args.save,
            args.weight_iterations,
            overrides,
        )
        results.append(res)
        print(
            f"seed {seed}: rollouts {res['rollouts']}, test reward {res['reward']:.3f}, success "
            f"{100 * res['success']:.1f} %, K {res['K']}, wall {res['wall']:.1f} s, cpu "
            f"{res['cpu']:.1f} s (updates {res['update_cpu']:.1f} s)",
            flush=True,
        )
    med = {k: statistics.median(r[k] for r in results) for k in results[0]}
    print(
        f"median over {len(results)} seeds: rollouts {med['rollouts']:.0f}, test reward "
        f"{med['reward']:.3f}, success {100 * med['success']:.1f} %, K {med['K']:.0f}, wall "
        f"{med['wall']:.1f} s, cpu {med['cpu']:.1f} s"
    )
    print("machine at the end:", machine())


if __name__ == "__main__":
    main()
