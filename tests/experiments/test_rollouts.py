"""ParallelEvaluation: one batch over rollout workers gives the serial rewards, byte for byte
(docs/experiments.md, "Rollout workers"); dead workers, raising tasks and Ctrl-C."""

from __future__ import annotations

import functools
import inspect
import itertools
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ladips._io import npz_bytes
from ladips.experiments import ExperimentConfig, run_trial
from ladips.experiments.executor import single_threaded
from ladips.experiments.factory import build_task
from ladips.experiments.registry import TASKS
from ladips.experiments.rollouts import (
    ParallelEvaluation,
    RegisteredTask,
    RolloutWorkers,
    slice_bounds,
)
from ladips.experiments.trial import finish, start_trial, step
from ladips.policy import GaussianMixturePolicy
from ladips.tasks import (
    ContextualQuadratic,
    EvaluatesSubpolicies,
    PlanarReaching,
    ReportsSummary,
    TableTennis,
    Task,
)
from ladips.tasks.protocol import (
    DeclaresContextBounds,
    MeasuresTestPerformance,
    ProvidesLocalExperts,
)

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


# ------------------------------------------------------------------------------ test tasks


class _Line:
    """r = −‖θ − x‖² over dθ = 2, dx = 1 (the base of the test tasks)."""

    dim_context, dim_theta = 1, 2

    def sample_contexts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(-1, 1, size=(n, 1))

    def evaluate(self, contexts, thetas, components=None):
        return -np.sum((thetas - contexts) ** 2, axis=1)

    def initial_policy(self, K: int, rng: np.random.Generator) -> GaussianMixturePolicy:
        return GaussianMixturePolicy.from_means(
            rng.standard_normal((K, 2)), np.eye(2), dim_context=1
        )


class Noisy(_Line):
    """Evaluates randomly: reward plus noise from the row's seed."""

    random_evaluation = True

    def evaluate(self, contexts, thetas, components=None, *, seeds):
        noise = np.array([np.random.default_rng(s).standard_normal() for s in seeds])
        return super().evaluate(contexts, thetas) + noise


class Raising(_Line):
    """Raises on any row whose context exceeds ``limit``."""

    def __init__(self, limit: float = 0.5) -> None:
        self.limit = limit

    def evaluate(self, contexts, thetas, components=None):
        if np.any(contexts[:, 0] > self.limit):
            raise FloatingPointError(f"context above {self.limit}")
        return super().evaluate(contexts, thetas)


class Sleepy(_Line):
    """Sleeps ``seconds`` per slice after writing ``<folder>/<pid>`` (so a test sees it running)."""

    def __init__(self, folder: str = "", seconds: float = 0.0) -> None:
        self.folder, self.seconds = folder, seconds

    def evaluate(self, contexts, thetas, components=None):
        if self.folder:
            Path(self.folder, str(os.getpid())).touch()
        time.sleep(self.seconds)
        return super().evaluate(contexts, thetas)


def _serial(task: Task, contexts, thetas, components, **kwargs) -> np.ndarray:
    return type(task).evaluate(task, contexts, thetas, components, **kwargs)


def _batch(task: Task, n: int, K: int = 4, seed: int = 0):
    rng = np.random.default_rng(seed)
    policy = task.initial_policy(K, rng)
    contexts = task.sample_contexts(n, rng)
    thetas, components = policy.sample(contexts, rng)
    return contexts, thetas, components


def _mujoco(cls: type) -> dict[str, str]:
    """The option that selects MuJoCo (``simulator=`` after issue 16, ``physics=`` before)."""
    name = "simulator" if "simulator" in inspect.signature(cls).parameters else "physics"
    return {name: "mujoco"}


@pytest.fixture(scope="module")
def pool():
    with RolloutWorkers(2) as workers:
        yield workers


# ------------------------------------------------------------------------------ slicing


def test_slices_are_contiguous_aligned_cover_every_row_and_balanced():
    assert slice_bounds(7, 3) == [(0, 3), (3, 5), (5, 7)]
    assert slice_bounds(2, 5) == [(0, 1), (1, 2)]
    assert slice_bounds(50, 2, align=8) == [(0, 24), (24, 50)]
    assert slice_bounds(9, 2, align=8) == [(0, 9)]  # no slice shorter than align
    assert slice_bounds(5, 3, align=8) == [(0, 5)]
    for n in range(1, 60):
        for k in range(1, 9):
            for align in (1, 2, 8):
                bounds = slice_bounds(n, k, align)
                assert bounds[0][0] == 0 and bounds[-1][1] == n
                assert all(a[1] == b[0] for a, b in itertools.pairwise(bounds))
                assert all(a % align == 0 and (b - a >= align or n < align) for a, b in bounds)
                units = [(b - a) // align for a, b in bounds[:-1]]
                assert not units or max(units) - min(units) <= 1
                assert len(bounds) == min(max(1, n // align), k)


# ------------------------------------------------------------------------------ equality


@pytest.mark.parametrize(
    ("name", "options", "n"),
    [
        ("quadratic", {}, 23),
        ("four-optima", {"dim_theta": 3}, 23),
        ("reaching", {}, 41),
        ("reaching", {"tracking": "ideal"}, 41),
    ],
)
def test_rewards_equal_serial_for_one_to_three_slices_per_worker(pool, name, options, n):
    recipe = RegisteredTask(name, options)
    task = recipe()
    batch = _batch(task, n)
    expected = _serial(task, *batch).tobytes()
    for slices in (1, 2, 3):
        with ParallelEvaluation(recipe, pool, slices_per_worker=slices) as parallel:
            assert parallel.evaluate(*batch).tobytes() == expected


SHIPPED = [
    (RegisteredTask("quadratic"), 29),
    (RegisteredTask("four-optima"), 29),
    (RegisteredTask("reaching"), 29),
    (RegisteredTask("reaching", {"tracking": "ideal"}), 29),
    (RegisteredTask("reaching", _mujoco(PlanarReaching)), 17),
    (RegisteredTask("table-tennis"), 29),
    (RegisteredTask("table-tennis", _mujoco(TableTennis)), 17),
    (RegisteredTask("table-tennis-arrival"), 29),
    (RegisteredTask("table-tennis-arrival", {"simulator": "mujoco"}), 17),
    (RegisteredTask("obstacle"), 29),
]
"""Every shipped task (fast and MuJoCo simulators) with a batch size that is no multiple of the
slice alignment."""

FAST = [(recipe, 17) for recipe, _ in SHIPPED if "mujoco" not in recipe.options.values()]
"""The shipped tasks without MuJoCo, smaller batches: the default suite's shortened form."""


def _check_shipped(workers: RolloutWorkers, cases) -> None:
    for recipe, n in cases:
        task = recipe()
        batch = _batch(task, n, K=4)
        with ParallelEvaluation(recipe, workers, local=task) as parallel:
            rewards = parallel.evaluate(*batch)
        assert rewards.tobytes() == _serial(task, *batch).tobytes(), recipe


def test_every_shipped_task_without_mujoco_gives_serial_rewards_with_two_workers(pool):
    assert {recipe.name for recipe, _ in FAST} == set(TASKS.names())
    _check_shipped(pool, FAST)


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2, 3])
def test_every_shipped_task_gives_serial_rewards_with_one_two_three_workers(workers):
    with RolloutWorkers(workers) as shared:
        _check_shipped(shared, SHIPPED)


@pytest.mark.slow
def test_table_tennis_evaluation_of_subpolicies_is_the_serial_one_and_runs_in_the_workers():
    recipe = RegisteredTask("table-tennis")
    serial_task = recipe()
    policy = serial_task.initial_policy(4, np.random.default_rng(1))
    expected = serial_task.evaluate_subpolicies(policy, np.random.default_rng(2), 3)
    with ParallelEvaluation(recipe, 2) as parallel:
        assert isinstance(parallel, EvaluatesSubpolicies) and isinstance(parallel, ReportsSummary)
        got = parallel.evaluate_subpolicies(policy, np.random.default_rng(2), 3)
    assert got.keys() == expected.keys()
    for key in expected:
        assert np.asarray(got[key]).tobytes() == np.asarray(expected[key]).tobytes(), key


def test_the_wrapper_is_a_task_with_the_local_tasks_protocols_and_gives_evaluate_back(pool):
    task = PlanarReaching(tracking="ideal")
    with ParallelEvaluation(
        RegisteredTask("reaching", {"tracking": "ideal"}), pool, local=task
    ) as p:
        assert isinstance(p, Task) and isinstance(p, EvaluatesSubpolicies)
        assert (p.dim_context, p.dim_theta) == (task.dim_context, task.dim_theta)
        assert p.reward_axis == task.reward_axis
        assert "evaluate" in vars(task)  # routed through the workers while open
    assert "evaluate" not in vars(task)
    plain = ParallelEvaluation(ContextualQuadratic, pool)
    assert not isinstance(plain, EvaluatesSubpolicies) and isinstance(plain, Task)
    plain.close()
    with pytest.raises(RuntimeError, match="closed"):
        plain.evaluate(np.zeros((2, 1)), np.zeros((2, 5)))


def test_a_random_task_gets_its_rows_seeds_and_gives_the_same_rewards_however_sliced(pool):
    task = Noisy()
    batch = _batch(task, 11)[:2]
    seeds = np.random.default_rng(5).integers(0, 2**63, size=11)
    expected = _serial(task, *batch, None, seeds=seeds).tobytes()
    for slices in (1, 3):
        with ParallelEvaluation(
            Noisy, pool, rng=np.random.default_rng(5), slices_per_worker=slices
        ) as p:
            assert p.evaluate(*batch).tobytes() == expected  # seeds drawn from rng
            assert p.evaluate(*batch, seeds=seeds).tobytes() == expected
    with pytest.raises(ValueError, match="rng"):
        ParallelEvaluation(Noisy, pool)
    with (
        ParallelEvaluation(ContextualQuadratic, pool) as p,
        pytest.raises(ValueError, match="seeds"),
    ):
        p.evaluate(np.zeros((2, 1)), np.zeros((2, 5)), seeds=np.arange(2))


def _trial_arrays(config: ExperimentConfig, task: Task) -> dict[str, np.ndarray]:
    with single_threaded():
        state = start_trial(config, 0, task)
        while not state.done:
            step(state, task)
        return finish(state, task).arrays


@pytest.mark.parametrize(
    ("task", "samples"),
    [("reaching", 50), pytest.param("table-tennis", 20, marks=pytest.mark.slow)],
)
def test_a_trial_with_rollout_workers_gives_the_arrays_of_a_serial_trial(pool, task, samples):
    config = ExperimentConfig(
        task=task, components=3, iterations=2, samples=samples, trials=1, eval_samples=3
    )
    expected = run_trial(config, 0).arrays
    with ParallelEvaluation(functools.partial(build_task, config), pool) as parallel:
        arrays = _trial_arrays(config, parallel)
    assert npz_bytes(arrays) == npz_bytes(expected)


@pytest.mark.parametrize("task", ["obstacle", "table-tennis-arrival"])
def test_an_svsl_trial_with_rollout_workers_gives_the_arrays_of_a_serial_trial(pool, task):
    """A learner that chooses its contexts needs the task's box and start through the wrapper."""
    params = {"n_additions": 2, "iterations_per_component": 3, "weight_iterations": 1}
    if task == "table-tennis-arrival":
        params["remove_threshold"] = 0.0
    config = ExperimentConfig(
        task=task, algorithm="svsl", params=params, eval_every=4, eval_samples=3, trials=1
    )
    expected = run_trial(config, 0).arrays
    with ParallelEvaluation(functools.partial(build_task, config), pool) as parallel:
        for protocol in (DeclaresContextBounds, MeasuresTestPerformance, ProvidesLocalExperts):
            assert isinstance(parallel, protocol) == isinstance(parallel.local, protocol)
        arrays = _trial_arrays(config, parallel)
    assert npz_bytes(arrays) == npz_bytes(expected)


# ------------------------------------------------------------------------------ faults


def test_a_raising_task_raises_its_own_exception_naming_the_slice(pool):
    contexts = np.array([[0.0], [0.1], [0.2], [0.9], [0.0], [0.0]])
    with ParallelEvaluation(Raising, pool, slices_per_worker=1, align=1) as p:
        with pytest.raises(FloatingPointError, match=r"context above 0\.5") as info:
            p.evaluate(contexts, np.zeros((6, 2)))
        assert any("rows 3:6 (of 6)" in note for note in info.value.__notes__)
        assert p.evaluate(contexts[:3], np.zeros((3, 2))).shape == (3,)  # the workers live on


def test_a_worker_killed_during_a_slice_is_replaced_and_the_batch_gives_the_same_rewards(
    pool, tmp_path
):
    recipe = RegisteredTask(f"{__name__}:Sleepy", {"folder": str(tmp_path), "seconds": 0.5})
    task = recipe()
    batch = _batch(task, 8)
    killed: list[int] = []

    def kill_the_first_running_worker():
        deadline = time.monotonic() + 60
        while not killed and time.monotonic() < deadline:
            for started in tmp_path.iterdir():
                os.kill(int(started.name), signal.SIGKILL)
                killed.append(int(started.name))
                return
            time.sleep(0.01)

    with ParallelEvaluation(recipe, pool, local=task, align=1) as p:
        killer = threading.Thread(target=kill_the_first_running_worker)
        killer.start()
        rewards = p.evaluate(*batch)
        killer.join()
        assert killed and killed[0] not in p.workers.pids
    assert rewards.tobytes() == _serial(task, *batch).tobytes()


@pytest.mark.slow
def test_a_worker_killed_during_a_trial_leaves_its_arrays_those_of_a_serial_trial(tmp_path):
    def config(folder: Path) -> ExperimentConfig:
        options = {"folder": str(folder), "seconds": 0.3}
        return ExperimentConfig(
            task=f"{__name__}:Sleepy", task_options=options, components=2, iterations=3,
            samples=24, trials=1, eval_samples=2,
        )  # fmt: skip

    (tmp_path / "serial").mkdir()
    (tmp_path / "workers").mkdir()
    expected = run_trial(config(tmp_path / "serial"), 0).arrays
    killed: list[int] = []

    def kill_once_a_worker_runs():
        deadline = time.monotonic() + 120
        while not killed and time.monotonic() < deadline:
            for started in (tmp_path / "workers").iterdir():
                os.kill(int(started.name), signal.SIGKILL)
                killed.append(int(started.name))
                return
            time.sleep(0.01)

    killer = threading.Thread(target=kill_once_a_worker_runs)
    killer.start()
    recipe = functools.partial(build_task, config(tmp_path / "workers"))
    with ParallelEvaluation(recipe, 2, local=build_task(config(tmp_path))) as parallel:
        arrays = _trial_arrays(config(tmp_path / "workers"), parallel)
    killer.join()
    assert killed
    assert npz_bytes(arrays) == npz_bytes(expected)


@pytest.mark.parametrize("taken_by", ["main thread", "another thread"])
def test_ctrl_c_stops_every_worker(tmp_path, taken_by):
    """A Ctrl-C is a process-directed signal that the kernel may hand to any thread: taken by
    another thread, it must still stop the batch at once (the main thread, waiting on the slices'
    results, wakes to run its handler) and not when the 30 s slice ends."""
    # Python turns SIGINT into KeyboardInterrupt only if SIGINT was not ignored at its start; a
    # shell ignores it in the commands it starts in the background (`cmd &`, as CI may be run)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    recipe = RegisteredTask(f"{__name__}:Sleepy", {"folder": str(tmp_path), "seconds": 30.0})
    p = ParallelEvaluation(recipe, 1)
    started = time.monotonic()

    def interrupt_once_a_slice_runs():
        while not any(tmp_path.iterdir()):
            time.sleep(0.01)
        thread = (
            threading.main_thread() if taken_by == "main thread" else threading.current_thread()
        )
        signal.pthread_kill(thread.ident, signal.SIGINT)

    threading.Thread(target=interrupt_once_a_slice_runs, daemon=True).start()
    try:
        with pytest.raises(KeyboardInterrupt):
            p.evaluate(*_batch(p.local, 4))
    finally:
        signal.signal(signal.SIGINT, previous)
    pids = [int(f.name) for f in tmp_path.iterdir()]
    assert time.monotonic() - started < 20
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    p.close()


# ------------------------------------------------------------------------------ Ray


@pytest.fixture(scope="module")
def ray_cluster():
    """A two-node loopback Ray cluster (one CPU per node), connected, stopped after."""
    ray = pytest.importorskip("ray", reason="rollout workers on Ray need ray: ladips[ray]")
    from ladips.experiments.ray_executor import RayExecutor

    from .ray_cluster import Cluster

    cluster = Cluster()
    try:
        with RayExecutor(address=cluster.address):
            yield cluster
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.stop()


@pytest.mark.slow
@pytest.mark.xdist_group("ray")
@pytest.mark.parametrize("workers", [1, 2, 3])
def test_ray_actors_on_two_nodes_give_serial_rewards_for_every_shipped_task(ray_cluster, workers):
    import ray

    assert sum(node["Alive"] for node in ray.nodes()) == 2
    with RolloutWorkers(workers, "ray", ray_cpus=0.5) as actors:
        assert len(actors.pids) == workers
        _check_shipped(actors, SHIPPED)


@pytest.mark.slow
@pytest.mark.xdist_group("ray")
def test_a_dead_ray_actor_is_replaced_and_the_batch_gives_the_same_rewards(ray_cluster):
    recipe = RegisteredTask("reaching")
    task = recipe()
    batch = _batch(task, 29)
    with ParallelEvaluation(recipe, 2, backend="ray", local=task) as parallel:
        first = parallel.evaluate(*batch)
        victim = min(parallel.workers.pids)
        os.kill(victim, signal.SIGKILL)
        again = parallel.evaluate(*batch)
        assert victim not in parallel.workers.pids
    assert first.tobytes() == again.tobytes() == _serial(task, *batch).tobytes()
