import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import ladips.experiments.runner as runner
from ladips.experiments import ResultFileError, execute_trial, run_experiment
from ladips.experiments.checkpoint import CheckpointMismatch, load_checkpoint, read_status
from ladips.experiments.results import trial_folder


def _interrupt_at(monkeypatch, iteration, error=KeyboardInterrupt):
    real_step = runner.step

    def step(state, task):  # an interrupt that arrives during iteration `iteration` + 1
        if state.iteration == iteration:
            raise error("stop")
        return real_step(state, task)

    monkeypatch.setattr(runner, "step", step)


def test_interrupted_trial_is_marked_and_resumes_bit_identically(toy_config, tmp_path, monkeypatch):
    config = toy_config.replace(iterations=5)
    execute_trial(config, 0, tmp_path / "straight")
    _interrupt_at(monkeypatch, 2)
    with pytest.raises(KeyboardInterrupt):
        execute_trial(config, 0, tmp_path / "resumed")
    folder = trial_folder(tmp_path / "resumed", 0)
    status = read_status(folder)
    assert status["state"] == "interrupted" and status["iteration"] == 2
    assert load_checkpoint(folder, config, 0).iteration == 2
    monkeypatch.undo()
    summary = execute_trial(config, 0, tmp_path / "resumed")
    assert summary == {"index": 0, "state": "completed", "resumed_from": 2}
    assert not (folder / "checkpoint.pkl").exists()
    straight = trial_folder(tmp_path / "straight", 0) / "result.npz"
    assert (folder / "result.npz").read_bytes() == straight.read_bytes()
    assert execute_trial(config, 0, tmp_path / "resumed")["state"] == "skipped"


def test_failed_trial_records_its_traceback_and_others_complete(toy_config, tmp_path, monkeypatch):
    real_step = runner.step

    def step(state, task):
        if state.index == 1:
            raise FloatingPointError("reward exploded")
        return real_step(state, task)

    monkeypatch.setattr(runner, "step", step)
    outcome = run_experiment(toy_config, tmp_path, progress=False)
    assert outcome.completed == [0]
    assert "FloatingPointError: reward exploded" in outcome.failed[1]
    status = read_status(trial_folder(tmp_path, 1))
    assert status["state"] == "failed" and "reward exploded" in status["traceback"]


def test_another_configuration_is_refused_unless_restart(toy_config, tmp_path):
    run_experiment(toy_config, tmp_path, progress=False)
    other = toy_config.replace(seed=5)
    with pytest.raises(CheckpointMismatch, match=r"another configuration.*--restart"):
        run_experiment(other, tmp_path, progress=False)
    outcome = run_experiment(other, tmp_path, progress=False, restart=True)
    assert outcome.completed == [0, 1]
    assert json.loads((tmp_path / "run.json").read_text())["trial_hash"] == other.trial_hash()


def test_more_trials_extend_a_finished_run(toy_config, tmp_path):
    run_experiment(toy_config, tmp_path, progress=False)
    before = (trial_folder(tmp_path, 0) / "result.npz").stat().st_mtime_ns
    outcome = run_experiment(toy_config.replace(trials=3), tmp_path, progress=False)
    assert outcome.completed == [0, 1, 2]
    assert (trial_folder(tmp_path, 0) / "result.npz").stat().st_mtime_ns == before


def test_checkpoint_of_another_configuration_or_corrupt_is_refused(
    toy_config, tmp_path, monkeypatch
):
    _interrupt_at(monkeypatch, 1)
    with pytest.raises(KeyboardInterrupt):
        execute_trial(toy_config, 0, tmp_path)
    monkeypatch.undo()
    with pytest.raises(CheckpointMismatch, match=r"checkpoint\.pkl: written for another"):
        execute_trial(toy_config.replace(samples=41), 0, tmp_path)
    path = trial_folder(tmp_path, 0) / "checkpoint.pkl"
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ResultFileError, match=r"checkpoint\.pkl: truncated or corrupt"):
        execute_trial(toy_config, 0, tmp_path)
    path.write_bytes(b"garbage")
    with pytest.raises(ResultFileError, match="not a ladips checkpoint"):
        execute_trial(toy_config, 0, tmp_path)


def test_stray_temporary_files_are_removed_on_start(toy_config, tmp_path):
    folder = trial_folder(tmp_path, 0)
    folder.mkdir(parents=True)
    stray = [tmp_path / ".run.json.abc.tmp", folder / ".result.npz.x1.tmp"]
    for path in stray:
        path.write_bytes(b"half")
    run_experiment(toy_config, tmp_path, progress=False)
    assert not any(path.exists() for path in stray)


def test_a_trial_running_in_a_live_process_is_not_taken_over(toy_config, tmp_path):
    folder = trial_folder(tmp_path, 0)
    folder.mkdir(parents=True)
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        status = {
            "state": "running",
            "pid": sleeper.pid,
            "host": os.uname().nodename,
            "updated": time.time(),
            "iteration": 1,
        }
        (folder / "status.json").write_text(json.dumps(status))
        with pytest.raises(RuntimeError, match="being run by process"):
            execute_trial(toy_config, 0, tmp_path)
        status["updated"] = time.time() - 1000  # stale heartbeat: taken over
        (folder / "status.json").write_text(json.dumps(status))
        assert execute_trial(toy_config, 0, tmp_path)["state"] == "completed"
    finally:
        sleeper.kill()
        sleeper.wait()


def test_sigkill_then_resume_gives_the_same_result_files(tmp_path):
    """A run killed with SIGKILL in the middle resumes to byte-identical results."""
    args = [
        sys.executable,
        "-m",
        "ladips",
        "run",
        "quadratic",
        "--iterations",
        "60",
        "--samples",
        "40",
        "--components",
        "2",
        "--trials",
        "1",
        "--workers",
        "1",
        "--no-plot",
        "--no-progress",
    ]
    subprocess.run([*args, "--out", str(tmp_path / "straight")], check=True, capture_output=True)
    proc = subprocess.Popen(
        [*args, "--out", str(tmp_path / "killed")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    checkpoint = trial_folder(tmp_path / "killed", 0) / "checkpoint.pkl"
    deadline = time.monotonic() + 60
    while not checkpoint.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    subprocess.run([*args, "--out", str(tmp_path / "killed")], check=True, capture_output=True)
    a = trial_folder(tmp_path / "straight", 0) / "result.npz"
    b = trial_folder(tmp_path / "killed", 0) / "result.npz"
    assert a.read_bytes() == b.read_bytes()
    with np.load(b) as data:
        assert data["mean_reward"].shape == (60,)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_ctrl_c_mark_the_trial_interrupted(tmp_path, sig):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ladips",
            "run",
            "quadratic",
            "--iterations",
            "100000",
            "--samples",
            "40",
            "--components",
            "2",
            "--trials",
            "1",
            "--workers",
            "1",
            "--no-plot",
            "--out",
            str(out),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    checkpoint = trial_folder(out, 0) / "checkpoint.pkl"
    deadline = time.monotonic() + 60
    while not checkpoint.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == (143 if sig == signal.SIGTERM else 130)
    assert "interrupted; run the same command again to resume" in err
    status = read_status(trial_folder(out, 0))
    assert status["state"] == "interrupted"
    assert load_checkpoint(trial_folder(out, 0), _config_of(out), 0).iteration >= 1


def _config_of(run_folder):
    from ladips.experiments import ExperimentConfig

    return ExperimentConfig.from_dict(json.loads((run_folder / "run.json").read_text())["config"])


def test_a_full_disk_loses_no_earlier_result(toy_config, tmp_path, monkeypatch):
    import ladips.experiments.checkpoint as checkpoint

    run_experiment(toy_config, tmp_path, progress=False)
    kept = {i: (trial_folder(tmp_path, i) / "result.npz").read_bytes() for i in (0, 1)}

    def full(path, data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(checkpoint, "atomic_write_bytes", full)
    outcome = run_experiment(toy_config.replace(trials=3), tmp_path, progress=False)
    assert outcome.completed == [0, 1] and "No space left" in outcome.failed[2]
    assert read_status(trial_folder(tmp_path, 2))["state"] == "failed"
    monkeypatch.undo()
    for index, data in kept.items():
        assert (trial_folder(tmp_path, index) / "result.npz").read_bytes() == data
    assert run_experiment(toy_config.replace(trials=3), tmp_path, progress=False).completed == [
        0,
        1,
        2,
    ]


def _kill_storm(tmp_path, kills, seed):
    """SIGKILL a run `kills` times at random moments; every file must parse after each kill."""
    from ladips.experiments import load_trial

    args = [sys.executable, "-m", "ladips", "run", "quadratic", "--iterations", "120"]
    args += ["--samples", "40", "-K", "2", "--trials", "2", "--workers", "1", "--no-plot"]
    rng = np.random.default_rng(seed)
    subprocess.run([*args, "--out", str(tmp_path / "clean")], check=True, capture_output=True)
    out = tmp_path / "storm"
    for _ in range(kills):
        proc = subprocess.Popen([*args, "--out", str(out)], stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.6, 2.0))
        proc.kill()
        proc.wait()
        config = _config_of(out) if (out / "run.json").exists() else None
        for index in (0, 1):
            folder = trial_folder(out, index)
            if (folder / "status.json").exists():
                read_status(folder)
            if config is not None:
                load_checkpoint(folder, config, index)
            if (folder / "result.json").exists():
                load_trial(folder)
    subprocess.run([*args, "--out", str(out)], check=True, capture_output=True)
    for index in (0, 1):
        clean = (trial_folder(tmp_path / "clean", index) / "result.npz").read_bytes()
        assert (trial_folder(out, index) / "result.npz").read_bytes() == clean


@pytest.mark.slow
def test_kill_storm(tmp_path):
    """25 kills; the default suite's short form is test_sigkill_then_resume_gives_the_same_result_files."""
    _kill_storm(tmp_path, kills=25, seed=1)


def test_kill_storm_short(tmp_path):
    """The default suite's shortened kill storm: 3 SIGKILLs at random moments."""
    _kill_storm(tmp_path, kills=3, seed=2)
