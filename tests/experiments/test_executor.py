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
