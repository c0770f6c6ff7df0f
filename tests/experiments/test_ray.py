"""The Ray backend on a real two-node cluster started on this machine (loopback only; the cluster
is :class:`tests.experiments.ray_cluster.Cluster`)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import threading
import time
from pathlib import Path

import pytest

from ladips._io import npz_bytes
from ladips.experiments import ExperimentConfig, run_experiment, run_trial
from ladips.experiments.results import read_json, trial_folder
from ladips.experiments.sweep import run_sweep, sweep_from_dict

ray = pytest.importorskip("ray", reason="the Ray backend needs ray: pip install 'ladips[ray]'")

from ladips.experiments.ray_executor import RayExecutor  # noqa: E402

from .ray_cluster import Cluster, ray_bin  # noqa: E402

pytestmark = [pytest.mark.xdist_group("ray"), pytest.mark.filterwarnings("ignore")]


@pytest.fixture(scope="module")
def cluster():
    if shutil.which(ray_bin()) is None:
        pytest.skip("the ray command is not installed next to this Python")
    c = Cluster()
    try:
        yield c
    finally:
        if ray.is_initialized():
            ray.shutdown()
        c.stop()


def _config(**changes) -> ExperimentConfig:
    fields = dict(
        task="reaching",
        algorithm="ladips",
        components=2,
        iterations=3,
        samples=60,
        trials=2,
        seed=7,
        task_options={"tracking": "ideal"},
    )
    fields.update(changes)
    return ExperimentConfig(**fields)


def _npz(folder: Path, index: int) -> bytes:
    return (trial_folder(folder, index) / "result.npz").read_bytes()


def _trial_record(folder: Path, index: int) -> dict:
    """A trial's result.json but for its wall times."""
    record = read_json(trial_folder(folder, index) / "result.json")
    del record["wall_time"]
    return record


def test_local_pool_and_two_node_cluster_give_byte_identical_results(cluster, tmp_path):
    config = _config()
    local = run_experiment(config, tmp_path / "local", workers=2, progress=False)
    with RayExecutor(address=cluster.address) as executor:
        assert executor.workers == 2 and cluster.alive_nodes() == 2
        remote = run_experiment(config, tmp_path / "ray", executor=executor, progress=False)
    assert local.completed == remote.completed == [0, 1]
    for index in (0, 1):
        assert _npz(tmp_path / "local", index) == _npz(tmp_path / "ray", index)
    assert (tmp_path / "ray" / "run.json").read_bytes() == (
        tmp_path / "local" / "run.json"
    ).read_bytes()


def test_svsl_on_the_cluster_gives_the_local_result_files(cluster, tmp_path):
    """A learner that chooses its contexts runs on Ray like any other (issue 17)."""
    from .conftest import SVSL_TINY

    config = ExperimentConfig(
        task="obstacle", algorithm="svsl", params=SVSL_TINY, eval_every=4, trials=2, seed=3
    )
    local = run_experiment(config, tmp_path / "local", workers=1, progress=False)
    with RayExecutor(address=cluster.address) as executor:
        remote = run_experiment(config, tmp_path / "ray", executor=executor, progress=False)
    assert local.completed == remote.completed == [0, 1]
    for index in (0, 1):
        assert _npz(tmp_path / "local", index) == _npz(tmp_path / "ray", index)
        assert _trial_record(tmp_path / "local", index) == _trial_record(tmp_path / "ray", index)
    # the run's record (configuration, trial hash, versions) too: the backend is not in it
    assert (tmp_path / "ray" / "run.json").read_bytes() == (
        tmp_path / "local" / "run.json"
    ).read_bytes()


def _sweep(**base):
    return sweep_from_dict(
        {
            "base": {
                key: value
                for key, value in {**_config().to_dict(), **base}.items()
                if key not in ("format", "label")
            },
            "grid": {"alpha": ["ln1", "ln2"]},
        }
    )


def test_sweep_completes_on_ray_and_a_second_run_skips_everything(cluster, tmp_path):
    sweep = _sweep()
    options = {"address": cluster.address}
    first = run_sweep(sweep, tmp_path, backend="ray", executor_options=options, progress=False)
    assert (first.completed, first.skipped, first.failed) == (4, 0, {})
    again = run_sweep(sweep, tmp_path, backend="ray", executor_options=options, progress=False)
    assert (again.completed, again.skipped, again.failed) == (4, 4, {})
    info = read_json(tmp_path / "sweep.json")
    assert [p["name"] for p in info["points"]] == ["alpha=ln1", "alpha=ln2"]


def test_a_failing_trial_is_retried_then_reported_while_the_sweep_goes_on(cluster, tmp_path):
    sweep = _sweep()
    broken = trial_folder(tmp_path / "alpha=ln2", 1)
    broken.mkdir(parents=True)
    (broken / "checkpoint.pkl").write_bytes(b"not a checkpoint")  # fails on every attempt
    outcome = run_sweep(
        sweep,
        tmp_path,
        backend="ray",
        executor_options={"address": cluster.address},
        progress=False,
    )
    assert outcome.completed == 3
    assert list(outcome.failed) == ["alpha=ln2"] and list(outcome.failed["alpha=ln2"]) == [1]
    assert "checkpoint.pkl" in outcome.failed["alpha=ln2"][1]
    status = json.loads((broken / "status.json").read_text())
    assert status["state"] == "failed" and "Traceback" in status["traceback"]


def test_a_raising_job_is_submitted_twice_and_raises_its_own_exception(cluster):
    from ladips.experiments.config import ConfigError, parse_alpha

    with RayExecutor(address=cluster.address) as executor:
        job = executor.submit(parse_alpha, "ln(-1)")
        with pytest.raises(ConfigError, match="argument of ln"):
            job.result()
        assert job.attempts == 2
        assert executor.submit(parse_alpha, "ln1").result() == 0.0


def test_a_worker_node_killed_mid_sweep_costs_only_its_trial_progress(cluster, tmp_path):
    config = _config(iterations=50, samples=500)
    sweep = _sweep(iterations=50, samples=500)
    killed = threading.Event()

    def kill_when_running_on_the_worker_node():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not killed.is_set():
            for status_file in tmp_path.glob("*/trial_*/status.json"):
                with contextlib.suppress(OSError, ValueError):
                    status = json.loads(status_file.read_text())
                    pid = int(status["pid"])
                    if (
                        status["state"] == "running"
                        and status["iteration"] >= 1  # a heartbeat after ≥ 1 s: checkpoints
                        and os.getsid(pid) == cluster.worker
                    ):
                        cluster.kill_worker()
                        killed.set()
                        return
            time.sleep(0.05)

    watcher = threading.Thread(target=kill_when_running_on_the_worker_node, daemon=True)
    watcher.start()
    outcome = run_sweep(
        sweep,
        tmp_path,
        backend="ray",
        executor_options={"address": cluster.address},
        progress=False,
    )
    watcher.join()
    cluster.replace_worker()  # for any later test
    assert killed.is_set(), "no trial ran on the worker node"
    assert (outcome.completed, outcome.failed) == (4, {})
    for point in sweep.points:
        for index in range(config.trials):
            expected = npz_bytes(run_trial(point.config, index).arrays)
            assert _npz(tmp_path / point.name, index) == expected


def test_rollout_workers_as_ray_actors_give_the_serial_results_and_event_files(cluster, tmp_path):
    from .test_run_rollouts import check_events

    pytest.importorskip("tensorboardX")
    config = _config(components=3, samples=50, eval_samples=3)
    serial = run_experiment(config, tmp_path / "serial", workers=1, progress=False)
    lines: list[str] = []
    with RayExecutor(address=cluster.address) as executor:
        remote = run_experiment(
            config.replace(rollout_workers=2),
            tmp_path / "ray",
            executor=executor,
            progress=False,
            tensorboard=True,
            announce=lines.append,
        )
    # two actors of one CPU each on the two one-CPU nodes: one trial at a time, whose own CPU
    # Ray lends to the actors while the trial waits for them
    assert lines == ["1 trial at a time × 2 rollout workers each on 2 cores"]
    assert serial.completed == remote.completed == [0, 1] and not remote.failed
    for index in (0, 1):
        assert _npz(tmp_path / "serial", index) == _npz(tmp_path / "ray", index)
        check_events(tmp_path / "ray" / "tensorboard" / f"trial_{index:03d}", config.iterations)
