"""Rollout workers and TensorBoard event files in a run (issue 18): ``rollout_workers`` /
``--rollout-workers``, the cores shared by trials × rollout workers, ``--tensorboard``."""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ladips.experiments import ExperimentConfig
from ladips.experiments import runner as runner_module
from ladips.experiments.config import ConfigError
from ladips.experiments.results import trial_folder
from ladips.experiments.rollouts import ParallelEvaluation
from ladips.experiments.runner import (
    CoreShare,
    default_run_options,
    execute_trial,
    run_experiment,
    share_cores,
)
from ladips.experiments.tensorboard import trial_log_dir
from ladips.experiments.trial import PHASES

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _config(**changes) -> ExperimentConfig:
    fields = dict(task="reaching", components=3, iterations=3, samples=50, trials=2, eval_samples=3)
    return ExperimentConfig(**{**fields, **changes})


def _arrays(folder: Path, index: int) -> dict[str, np.ndarray]:
    with np.load(trial_folder(folder, index) / "result.npz") as data:
        return {key: data[key] for key in data.files}


def assert_same_results(a: Path, b: Path, trials: int) -> None:
    """Every result array of every trial equal, bit for bit (dtype, shape and bytes)."""
    for index in range(trials):
        first, second = _arrays(a, index), _arrays(b, index)
        assert first.keys() == second.keys()
        for key in first:
            assert first[key].dtype == second[key].dtype, key
            assert first[key].shape == second[key].shape, key
            assert first[key].tobytes() == second[key].tobytes(), key


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory) -> Path:
    """The reference: the trials of :func:`_config` without rollout workers."""
    folder = tmp_path_factory.mktemp("serial")
    run_experiment(_config(), folder, workers=1, progress=False)
    return folder


# ------------------------------------------------------------------------------ configuration


def test_rollout_workers_is_checked_and_not_hashed():
    config = _config()
    assert config.rollout_workers == 1
    assert config.replace(rollout_workers=3).trial_hash() == config.trial_hash()
    with pytest.raises(ConfigError, match="rollout_workers must be ≥ 1"):
        _config(rollout_workers=0)
    with pytest.raises(ConfigError, match="rollout_workers must be an integer"):
        _config(rollout_workers="2")


@pytest.mark.parametrize(
    ("workers", "rollout", "cores", "trials", "backend", "expected"),
    [
        (0, 1, 4, 10, "local", CoreShare(4, 1, 4)),
        (0, 2, 4, 10, "local", CoreShare(2, 2, 4, pool=2)),
        (0, 3, 4, 10, "local", CoreShare(1, 3, 4, pool=1)),
        (0, 2, 8, 3, "local", CoreShare(3, 2, 8, pool=4)),
        (3, 2, 4, 10, "local", CoreShare(3, 2, 4)),  # asked for: kept, oversubscribed
        (0, 2, 5, 10, "ray", CoreShare(2, 2, 5)),
        (0, 1, 5, 10, "ray", CoreShare(5, 1, 5)),
    ],
)
def test_trials_at_a_time_times_rollout_workers_fit_the_cores(
    workers, rollout, cores, trials, backend, expected
):
    share = share_cores(workers, rollout, cores=cores, trials=trials, backend=backend)
    assert share == expected
    assert share.oversubscribed == (share.trials * rollout > cores)


def test_the_line_says_what_was_chosen_and_warns_when_oversubscribed():
    assert CoreShare(2, 2, 4).line() == "2 trials at a time × 2 rollout workers each on 4 cores"
    assert CoreShare(1, 1, 1).line() == "1 trial at a time × 1 rollout worker each on 1 core"
    assert "oversubscribed: 6 processes compete for 4 cores" in CoreShare(3, 2, 4).line()
    with pytest.raises(ValueError, match="rollout_workers: 3 Ray actors per trial need 3 CPUs"):
        share_cores(0, 3, cores=2, trials=1, backend="ray")
    with pytest.raises(ValueError, match="rollout_workers must be an integer ≥ 1"):
        share_cores(0, 0, cores=2, trials=1)


# ------------------------------------------------------------------------------ results


def test_a_run_with_two_local_rollout_workers_gives_the_serial_results(serial_run, tmp_path):
    lines: list[str] = []
    outcome = run_experiment(
        _config(rollout_workers=2), tmp_path, workers=1, progress=False, announce=lines.append
    )
    assert outcome.completed == [0, 1] and not outcome.failed
    assert len(lines) == 1 and lines[0].startswith("1 trial at a time × 2 rollout workers each on")
    assert_same_results(tmp_path, serial_run, 2)


def test_rollout_workers_given_to_the_run_override_the_configuration(serial_run, tmp_path):
    seen: list[int] = []
    real = runner_module.step

    def stepping(state, task, timing=None):
        seen.append(task.workers.workers if isinstance(task, ParallelEvaluation) else 1)
        return real(state, task, timing)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(runner_module, "step", stepping)
        run_experiment(_config(trials=1), tmp_path, workers=1, rollout_workers=3, progress=False)
    assert set(seen) == {3}
    assert_same_results(tmp_path, serial_run, 1)


def test_killing_a_rollout_worker_during_a_trial_leaves_the_results_unchanged(
    serial_run, tmp_path, monkeypatch
):
    killed: list[int] = []
    real = runner_module.step

    def kill_after_the_second_iteration(state, task, timing=None):
        record = real(state, task, timing)
        if state.iteration == 2 and not killed:
            assert isinstance(task, ParallelEvaluation)
            victim = min(task.workers.pids)
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)
            time.sleep(1.0)  # the pool notices: the next batch is submitted to a broken pool
        return record

    monkeypatch.setattr(runner_module, "step", kill_after_the_second_iteration)
    config = _config(rollout_workers=2, trials=1)
    outcome = run_experiment(config, tmp_path, workers=1, progress=False)
    assert killed and outcome.completed == [0] and not outcome.failed
    assert_same_results(tmp_path, serial_run, 1)


def test_an_interrupted_trial_stops_its_rollout_workers_and_resumes_to_the_serial_results(
    serial_run, tmp_path, monkeypatch
):
    pids: list[int] = []
    real = runner_module.step

    def interrupt_at_the_second_iteration(state, task, timing=None):
        if state.iteration == 1:
            pids.extend(task.workers.pids)
            raise KeyboardInterrupt
        return real(state, task, timing)

    config = _config(rollout_workers=2, trials=1)
    monkeypatch.setattr(runner_module, "step", interrupt_at_the_second_iteration)
    with pytest.raises(KeyboardInterrupt):
        execute_trial(config, 0, tmp_path)
    assert pids
    for pid in pids:  # the workers are stopped (and reaped) before the trial reports
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    monkeypatch.setattr(runner_module, "step", real)
    assert execute_trial(config, 0, tmp_path)["resumed_from"] == 1
    assert_same_results(tmp_path, serial_run, 1)


# ------------------------------------------------------------------------------ TensorBoard


def read_events(folder: Path) -> dict[str, list[int]]:
    """Tag -> the steps of its scalars, from every event file in ``folder`` (TensorBoard's
    reader; the test is skipped without it)."""
    reader = "tensorboard.backend.event_processing.event_accumulator"
    event_accumulator = pytest.importorskip(reader)
    acc = event_accumulator.EventAccumulator(str(folder), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [e.step for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


METRICS = ("mean_reward", "sub_reward/0", "active", "n_starved", "gating_entropy")
"""Tags every LaDiPS trial writes (besides ``tell_kl/k``, ``tell_entropy/k``, ``tell_ess/k`` and
the phase timings ``time/<phase>``)."""


def check_events(folder: Path, iterations: int) -> None:
    """One scalar per iteration per metric, steps 0 … iterations − 1."""
    events = read_events(folder)
    expected = [*METRICS, "tell_kl/0", "tell_entropy/2", "tell_ess/1"]
    expected += [f"time/{phase}" for phase in PHASES]
    for tag in expected:
        assert events.get(tag) == list(range(iterations)), tag
    assert all(steps == list(range(iterations)) for steps in events.values())


def test_the_event_files_of_every_trial_grow_every_iteration_during_a_run(tmp_path, monkeypatch):
    pytest.importorskip("tensorboardX")
    real = runner_module.step
    sizes: dict[int, list[int]] = {0: [], 1: []}

    def look_before_each_iteration(state, task, timing=None):
        folder = trial_log_dir(tmp_path, state.index)
        if state.iteration > 0:  # what the iterations so far wrote is on disk now
            check_events(folder, state.iteration)
        sizes[state.index].append(sum(f.stat().st_size for f in folder.iterdir()))
        return real(state, task, timing)

    monkeypatch.setattr(runner_module, "step", look_before_each_iteration)
    config = _config()
    with default_run_options(tensorboard=True):  # as ladips reproduce --tensorboard gives it
        run_experiment(config, tmp_path, workers=1, progress=False)
    for index in range(2):
        check_events(trial_log_dir(tmp_path, index), 3)
        assert sizes[index][0] < sizes[index][1] < sizes[index][2]
    assert not (trial_folder(tmp_path, 0) / "tensorboard").exists()  # no part of the results


def test_a_resumed_trial_writes_each_iteration_once_and_needs_no_event_files(tmp_path, monkeypatch):
    pytest.importorskip("tensorboardX")
    real = runner_module.step

    def interrupt_at_the_third_iteration(state, task, timing=None):
        if state.iteration == 2:
            raise KeyboardInterrupt
        return real(state, task, timing)

    config = _config(trials=1)
    monkeypatch.setattr(runner_module, "step", interrupt_at_the_third_iteration)
    with pytest.raises(KeyboardInterrupt):
        execute_trial(config, 0, tmp_path, tensorboard=True)
    monkeypatch.setattr(runner_module, "step", real)
    assert execute_trial(config, 0, tmp_path, tensorboard=True)["resumed_from"] == 2
    check_events(trial_log_dir(tmp_path, 0), 3)
    assert len(list(trial_log_dir(tmp_path, 0).iterdir())) == 2  # one file per attempt


def test_without_tensorboardx_a_run_stops_before_any_trial_naming_the_extra(tmp_path, monkeypatch):
    for name in [m for m in sys.modules if m.split(".")[0] == "tensorboardX"]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    with pytest.raises(ImportError, match=r"pip install 'ladips\[tensorboard\]'"):
        run_experiment(_config(), tmp_path, workers=1, progress=False, tensorboard=True)
    assert not (tmp_path / "run.json").exists()


# ------------------------------------------------------------------------------ SIGTERM


def test_sigterm_stops_the_rollout_workers_and_the_run_resumes_to_the_serial_results(tmp_path):
    import threading

    from ladips.cli import main
    from ladips.experiments.checkpoint import read_status

    def argv(folder: Path, out: Path, *extra: str) -> list[str]:
        options = ["--folder", str(folder), "--seconds", "0.2"]
        return [
            "run", "tests.experiments.test_rollouts:Sleepy", *options, "--components", "2",
            "--iterations", "3", "--samples", "24", "--trials", "1", "--eval-samples", "2",
            "--workers", "1", "--no-progress", "--no-plot", "--out", str(out), *extra,
        ]  # fmt: skip

    serial, started = tmp_path / "serial", tmp_path / "started"
    serial.mkdir()
    started.mkdir()
    assert main(argv(serial, tmp_path / "serial_run")) == 0
    out = tmp_path / "rollout_run"

    def terminate_once_a_slice_runs():
        while not any(started.iterdir()):
            time.sleep(0.01)
        # to the main thread itself: a process-directed signal may be taken by this thread,
        # and the main thread, blocked on the slices' results, would see it only when they end
        signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)

    threading.Thread(target=terminate_once_a_slice_runs, daemon=True).start()
    assert main(argv(started, out, "--rollout-workers", "2")) == 143
    assert read_status(trial_folder(out, 0))["state"] == "interrupted"
    for pid in [int(f.name) for f in started.iterdir()]:  # every rollout worker is gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert main(argv(started, out, "--rollout-workers", "2")) == 0  # resumes
    assert_same_results(out, tmp_path / "serial_run", 1)
