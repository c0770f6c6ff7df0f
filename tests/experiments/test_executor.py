import os
import subprocess
import sys

import numpy as np
import pytest

from ladips.experiments import (
    LocalProcessExecutor,
    SequentialExecutor,
    make_executor,
    run_experiment,
)
from ladips.experiments.executor import single_threaded
from ladips.experiments.results import trial_folder


def _double(x):
    return 2 * x


def _fail():
    raise RuntimeError("boom")


def test_sequential_executor_runs_on_demand():
    calls = []
    job = SequentialExecutor().submit(lambda: calls.append(1) or 5)
    assert calls == []
    assert job.result() == 5 and job.done() and calls == [1]
    with pytest.raises(RuntimeError, match="boom"):
        SequentialExecutor().submit(_fail).result()


def test_local_process_executor_and_factory():
    with LocalProcessExecutor(2) as executor:
        assert [f.result() for f in [executor.submit(_double, i) for i in range(3)]] == [0, 2, 4]
    assert isinstance(make_executor(1), SequentialExecutor)
    pool = make_executor(2)
    assert isinstance(pool, LocalProcessExecutor) and pool.workers == 2
    pool.shutdown()


def test_single_threaded_restores_limits():
    from threadpoolctl import threadpool_info

    def blas():
        return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]

    before = blas()
    with single_threaded():
        assert all(n == 1 for n in blas())
    assert blas() == before


def test_same_seed_same_files_with_one_and_two_worker_processes(reaching_config, tmp_path):
    """Byte-identical result files whether trials run in this process or in two workers."""
    run_experiment(reaching_config, tmp_path / "one", workers=1, progress=False)
    run_experiment(reaching_config, tmp_path / "two", workers=2, progress=False)
    for index in range(reaching_config.trials):
        one = (trial_folder(tmp_path / "one", index) / "result.npz").read_bytes()
        two = (trial_folder(tmp_path / "two", index) / "result.npz").read_bytes()
        assert one == two
    a = (trial_folder(tmp_path / "one", 0) / "result.npz").read_bytes()
    b = (trial_folder(tmp_path / "one", 1) / "result.npz").read_bytes()
    assert a != b


def test_order_of_trials_does_not_matter(toy_config, tmp_path):
    """Running only trial 1 (a run with more trials skips nothing else) gives the same trial 1."""
    from ladips.experiments import execute_trial

    execute_trial(toy_config, 1, tmp_path / "alone")
    run_experiment(toy_config, tmp_path / "all", progress=False)
    with (
        np.load(trial_folder(tmp_path / "alone", 1) / "result.npz") as a,
        np.load(trial_folder(tmp_path / "all", 1) / "result.npz") as b,
    ):
        for key in a.files:
            np.testing.assert_array_equal(a[key], b[key])


def _spawn_orphan(tmp_path, watch):
    """A process that starts a child running ``watch`` (code with the parent pid as ``parent``),
    prints the child's pid and waits; SIGKILLing it orphans the child."""
    import subprocess
    import sys

    child = (
        "import os, signal, sys, time\n"
        "from ladips.experiments import executor\n"
        f"flag = {str(tmp_path / 'terminated')!r}\n"
        "def handler(*_):\n"
        "    open(flag, 'w').close()\n"
        "    os._exit(0)\n"
        "signal.signal(signal.SIGTERM, handler)\n"
        "parent = int(sys.argv[1])\n"
        f"{watch}\n"
        "open(flag + '.ready', 'w').close()\n"
        "time.sleep(60)\n"
    )
    middle = (
        "import os, subprocess, sys, time\n"
        f"subprocess.Popen([sys.executable, '-c', {child!r}, str(os.getpid())])\n"
        "time.sleep(60)\n"
    )
    return subprocess.Popen([sys.executable, "-c", middle])


@pytest.mark.parametrize(
    "watch",
    [
        "executor._die_with_parent(parent)",  # prctl(PR_SET_PDEATHSIG) on Linux
        "import threading\nthreading.Thread(target=executor._watch_parent, args=(parent,)).start()",
    ],
    ids=["default", "polling-fallback"],
)
def test_a_worker_dies_with_its_parent_even_on_sigkill(tmp_path, watch):
    """The parent-death watchdog of the workers: the orphan gets SIGTERM."""
    import time

    middle = _spawn_orphan(tmp_path, watch)
    try:
        deadline = time.monotonic() + 30
        while not (tmp_path / "terminated.ready").exists():
            assert time.monotonic() < deadline and middle.poll() is None
            time.sleep(0.01)
        assert not (tmp_path / "terminated").exists()
        middle.kill()
        middle.wait()
        deadline = time.monotonic() + 10
        while not (tmp_path / "terminated").exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert (tmp_path / "terminated").exists(), "the orphan did not get SIGTERM"
    finally:
        if middle.poll() is None:
            middle.kill()
            middle.wait()


def _sleep_forever():
    import time

    while True:
        time.sleep(0.01)


def test_terminate_stops_busy_workers_quickly():
    import time

    executor = LocalProcessExecutor(2)
    futures = [executor.submit(_sleep_forever) for _ in range(3)]
    time.sleep(0.5)
    processes = list(executor._pool._processes.values())
    start = time.monotonic()
    executor.terminate(timeout=5)
    assert time.monotonic() - start < 4
    assert not any(p.is_alive() for p in processes), [(p, p.exitcode) for p in processes]
    executor.shutdown()
    for future in futures:
        with pytest.raises(BaseException):  # noqa: B017 - cancelled or broken, not a result
            future.result(timeout=5)


def test_workers_compile_the_kernels_on_a_fresh_install(tmp_path):
    """A fresh install has no numba cache: every worker compiles the arm's kernels itself."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty_numba_cache")}
    args = [
        sys.executable,
        "-m",
        "ladips",
        "run",
        "reaching",
        "--iterations",
        "1",
        "--samples",
        "20",
        "--components",
        "2",
        "--eval-samples",
        "2",
        "--trials",
        "2",
        "--workers",
        "2",
        "--no-plot",
        "--no-progress",
        "--out",
        str(tmp_path / "run"),
    ]
    done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "run" / "trial_001" / "result.npz").exists()
