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
from tests.helpers import checkpointed_iteration, config_of, default_sigint


def _interrupt_at(monkeypatch, iteration, error=KeyboardInterrupt):
    real_step = runner.step

    def step(state, task):  # an interrupt that arrives during iteration `iteration` + 1
        if state.iteration == iteration:
            raise error("stop")
        return real_step(state, task)

    monkeypatch.setattr(runner, "step", step)


def _leave_unfinished(monkeypatch, config, folder):
    """Interrupt trial 0 of ``config`` during its second iteration, leaving its checkpoint."""
    _interrupt_at(monkeypatch, 1)
    with pytest.raises(KeyboardInterrupt):
        execute_trial(config, 0, folder)
    monkeypatch.undo()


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


def test_an_interrupted_svsl_trial_resumes_to_identical_files(svsl_config, tmp_path, monkeypatch):
    """A learner that chooses its contexts (SVSL: K grows, batches vary) resumes bit for bit; its
    checkpoints are written at the evaluated iterations (eval_every = 4)."""
    execute_trial(svsl_config, 0, tmp_path / "straight")
    _interrupt_at(monkeypatch, 10)
    with pytest.raises(KeyboardInterrupt):
        execute_trial(svsl_config, 0, tmp_path / "resumed")
    folder = trial_folder(tmp_path / "resumed", 0)
    assert read_status(folder)["iteration"] == 10
    assert load_checkpoint(folder, svsl_config, 0).iteration == 8
    monkeypatch.undo()
    summary = execute_trial(svsl_config, 0, tmp_path / "resumed")
    assert summary == {"index": 0, "state": "completed", "resumed_from": 8}
    straight = trial_folder(tmp_path / "straight", 0) / "result.npz"
    assert (folder / "result.npz").read_bytes() == straight.read_bytes()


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
    _leave_unfinished(monkeypatch, toy_config, tmp_path)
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
        with pytest.raises(runner.TrialBusy, match="being run by process"):
            execute_trial(toy_config, 0, tmp_path)
        assert read_status(folder) == status  # the other process's status is left alone
        status["updated"] = time.time() - 1000  # stale heartbeat: taken over
        (folder / "status.json").write_text(json.dumps(status))
        assert execute_trial(toy_config, 0, tmp_path)["state"] == "completed"
    finally:
        sleeper.kill()
        sleeper.wait()


SVSL_RUN = ["obstacle", "--algo", "svsl", "--n-additions", "2", "--iterations-per-component", "20"]
SVSL_RUN += ["--weight-iterations", "5", "--eval-every", "5"]
"""`ladips run` arguments of a small SVSL experiment: 3 × 20 + 5 = 65 iterations, checkpointed
every 5 (SVSL's default eval_every, 250, would checkpoint only the last)."""

SVSL_TINY_RUN = ["obstacle", "--algo", "svsl", "--n-additions", "2", "--iterations-per-component"]
SVSL_TINY_RUN += ["5", "--weight-iterations", "3", "--eval-every", "4", "--eval-samples", "3"]
"""`ladips run` arguments of SVSL's tiny schedule (conftest.SVSL_TINY): 3 phases of 5 iterations,
K = 1, 2, 3, and 3 weight steps, 18 iterations of 4 ms, checkpointed at 4, 8, 12, 16 and 18."""

_HELD = """
import sys, time
import ladips.experiments.runner as runner
from ladips.cli.main import main
step = runner.step
def held(state, task, *timing):
    if state.iteration == {hold}:
        time.sleep(300)
    return step(state, task, *timing)
runner.step = held
sys.exit(main(sys.argv[1:]))
"""
"""`ladips run` whose trials wait (until killed) before their iteration ``hold`` + 1 (with
``--workers 1``, where the trial runs in this process): a run too fast to be stopped at a chosen
iteration by watching its checkpoints (SVSL's tiny schedule: 18 iterations in 0.1 s) stops there,
and cannot end before the signal arrives however loaded the machine is."""


def _cli(out, *, iterations, trials, workers, run=None, hold=None):
    """`ladips run` of a small quadratic experiment (or of the task and learner ``run``, whose
    length is ``iterations``) into ``out``; with ``hold``, its trials wait after iteration ``hold``
    (:data:`_HELD`)."""
    if run is None:
        run = ["quadratic", "--iterations", str(iterations), "--samples", "40", "--components", "2"]
    start = ["-m", "ladips"] if hold is None else ["-c", _HELD.format(hold=int(hold))]
    return [
        sys.executable,
        *start,
        "run",
        *run,
        "--trials",
        str(trials),
        "--workers",
        str(workers),
        "--no-plot",
        "--no-progress",
        "--out",
        str(out),
    ]


def _wait_for_iteration(proc, out, trials, iteration, timeout=60.0):
    """Wait until every trial's checkpoint is at ``iteration`` or later."""
    deadline = time.monotonic() + timeout
    while any(checkpointed_iteration(out, i) < iteration for i in range(trials)):
        assert proc.poll() is None, "the run ended before it could be interrupted"
        assert time.monotonic() < deadline, "the run did not reach the interruption point"
        time.sleep(0.01)


def _gone(pid):
    """Whether process ``pid`` has ended (a zombie waiting to be reaped counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True
    except OSError:  # pragma: no cover - no /proc: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False


def _signal_run(out, sig, iterations, trials, workers, at_iteration, run=None, hold=None):
    """Start ``ladips run`` (with ``hold``: :data:`_HELD`), send ``sig`` to its main process once
    every trial has checkpointed ``at_iteration``, and require it to stop within 10 s; return the
    process, its stderr and the pids of its trials' processes."""
    proc = subprocess.Popen(
        _cli(out, iterations=iterations, trials=trials, workers=workers, run=run, hold=hold),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )
    try:
        _wait_for_iteration(proc, out, trials, at_iteration)
        pids = [read_status(trial_folder(out, i))["pid"] for i in range(trials)]
        proc.send_signal(sig)
        start = time.monotonic()
        _, err = proc.communicate(timeout=30)
        assert time.monotonic() - start < 10, "the run took too long to stop"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc, err, pids


def _trial_record(folder):
    """A trial's result.json but for its wall times."""
    record = json.loads((folder / "result.json").read_text())
    del record["wall_time"]
    return record


def _interrupt_and_resume(
    tmp_path, sig, *, workers, trials, seed, iterations=150, run=None, target=None, hold=None
):
    """Stop a run with ``sig`` (sent to its main process only) once its checkpoints reach
    ``target`` (default: a random iteration, seeded, 3 to 19), check that its trial processes
    ended, resume it, and check that the result files are identical to an uninterrupted run's
    (result.npz byte for byte, result.json but for the wall times). Returns the interrupted run's
    stderr and the statuses of its trials.

    The quadratic run has 150 iterations (about 4 s) so that it cannot finish between the checkpoint
    the test sees and the signal's arrival on a loaded machine: with 60 iterations a trial of the
    CI's parallel suite once ran from iteration 15 to its end in that gap. A shorter run is held
    after iteration ``hold`` (:data:`_HELD`; ``target`` ≤ ``hold``) instead, so that the signal
    arrives between the two."""
    out = tmp_path / "interrupted"
    if target is None:
        target = int(np.random.default_rng(seed).integers(3, min(20, iterations // 3)))
    last = iterations - 1 if hold is None else hold
    _, err, pids = _signal_run(out, sig, iterations, trials, workers, target, run, hold)
    deadline = time.monotonic() + 10
    while not all(_gone(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert all(_gone(pid) for pid in pids), "a trial's process outlived the run"
    statuses = [read_status(trial_folder(out, i)) for i in range(trials)]
    stopped = [checkpointed_iteration(out, i) for i in range(trials)]
    assert all(target <= n <= last for n in stopped), (target, last, stopped)
    config = config_of(out)
    # resumed in this process (faster than another `ladips run`; the same code)
    rerun = run_experiment(config.replace(workers=1), out, progress=False)
    assert rerun.completed == list(range(trials)) and not rerun.failed
    for index in range(trials):
        execute_trial(config, index, tmp_path / "straight")
        a = trial_folder(tmp_path / "straight", index)
        b = trial_folder(out, index)
        assert (a / "result.npz").read_bytes() == (b / "result.npz").read_bytes()
        assert _trial_record(a) == _trial_record(b)
    with np.load(trial_folder(out, 0) / "result.npz") as data:
        assert data["mean_reward"].shape == (iterations,)
    return err, statuses


def test_sigkill_then_resume_gives_the_same_result_files(tmp_path):
    """A run killed with SIGKILL at a random iteration resumes to byte-identical results."""
    _interrupt_and_resume(tmp_path, signal.SIGKILL, workers=1, trials=1, seed=3)


@pytest.mark.slow
def test_a_svsl_run_killed_with_sigkill_resumes_to_the_same_result_files(tmp_path):
    """Issue 17: kill and resume of an SVSL run (K grows, batches vary) give identical files; killed
    at a random moment after its checkpoint of iteration 10 (held before its last iteration, so
    that it cannot end first); 3 s. The default suite's short form is
    test_a_tiny_svsl_run_killed_with_sigkill_resumes_to_the_same_result_files."""
    _, statuses = _interrupt_and_resume(
        tmp_path, signal.SIGKILL, workers=1, trials=1, seed=6, iterations=65, run=SVSL_RUN, hold=64
    )
    assert statuses[0]["state"] == "running"  # killed: no chance to mark itself


@pytest.mark.parametrize("hold", [10, 17], ids=["K=2,mid-phase", "weight-phase"])
def test_a_tiny_svsl_run_killed_with_sigkill_resumes_to_the_same_result_files(tmp_path, hold):
    """SVSL's tiny schedule killed with SIGKILL after iteration ``hold`` (held there, :data:`_HELD`):
    after 10 iterations its checkpoint is that of iteration 8, with K = 2, and the rerun repeats
    iterations 9 and 10 and then adds the third component; after 17, that of 16, in the weight
    phase. The rerun's files are those of an uninterrupted run."""
    target = 4 * (hold // 4)  # the checkpoint before the hold (eval_every = 4)
    _, statuses = _interrupt_and_resume(
        tmp_path,
        signal.SIGKILL,
        workers=1,
        trials=1,
        seed=0,
        iterations=18,
        run=SVSL_TINY_RUN,
        target=target,
        hold=hold,
    )
    assert statuses[0]["state"] == "running"  # killed: no chance to mark itself


def test_sigkill_of_the_main_process_ends_its_workers_and_resumes(tmp_path):
    """SIGKILL of the main process of a `--workers 2` run: the workers die with it (their trials
    marked interrupted), and the rerun resumes them to byte-identical results."""
    _, statuses = _interrupt_and_resume(tmp_path, signal.SIGKILL, workers=2, trials=2, seed=4)
    assert [s["state"] for s in statuses] == ["interrupted", "interrupted"]


def test_sigint_to_the_main_process_stops_the_workers_and_resumes(tmp_path):
    """`kill -INT <main pid>` of a `--workers 2` run: the workers stop at once, the trials are marked
    interrupted (not completed) and resume bit-identically."""
    err, statuses = _interrupt_and_resume(tmp_path, signal.SIGINT, workers=2, trials=2, seed=5)
    assert "interrupted; run the same command again to resume" in err and "Traceback" not in err
    assert [s["state"] for s in statuses] == ["interrupted", "interrupted"]


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_ctrl_c_mark_the_trial_interrupted(tmp_path, sig, workers):
    """The signal goes to the main process only; with worker processes it must stop them too."""
    out = tmp_path / "run"
    proc, err, _ = _signal_run(out, sig, 100000, workers, workers, 1)
    assert proc.returncode == (143 if sig == signal.SIGTERM else 130)
    assert "interrupted; run the same command again to resume" in err
    assert "Traceback" not in err, err
    for index in range(workers):
        status = read_status(trial_folder(out, index))
        assert status["state"] == "interrupted"
        assert checkpointed_iteration(out, index) >= 1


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
        config = config_of(out) if (out / "run.json").exists() else None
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


def test_restart_deletes_only_the_files_of_a_run_folder(toy_config, tmp_path):
    """--restart never touches a folder that is not a run folder, and in a run folder removes only
    the trial_NNN folders and the package's figures."""
    own = tmp_path / "photos"
    for name in ("figures/holiday.png", "trial_photos/a.jpg", "trial_001/notes.txt"):
        (own / name).parent.mkdir(parents=True, exist_ok=True)
        (own / name).write_text("mine")
    assert run_experiment(toy_config, own, progress=False, restart=True).completed == [0, 1]
    for name in ("figures/holiday.png", "trial_photos/a.jpg", "trial_001/notes.txt"):
        assert (own / name).read_text() == "mine"

    run = tmp_path / "run"
    run_experiment(toy_config, run, progress=False)
    (run / "figures").mkdir()
    for name in ("figures/best_reward.png", "figures/mine.txt", "trial_photos/a.jpg"):
        (run / name).parent.mkdir(parents=True, exist_ok=True)
        (run / name).write_text("x")
    before = (trial_folder(run, 0) / "result.json").stat().st_mtime_ns
    run_experiment(toy_config.replace(seed=1), run, progress=False, restart=True)
    assert not (run / "figures" / "best_reward.png").exists()
    assert (run / "figures" / "mine.txt").exists() and (run / "trial_photos" / "a.jpg").exists()
    assert (trial_folder(run, 0) / "result.json").stat().st_mtime_ns != before


def test_a_truncated_result_file_is_an_error_not_a_completed_trial(toy_config, tmp_path):
    run_experiment(toy_config, tmp_path, progress=False)
    path = trial_folder(tmp_path, 1) / "result.npz"
    damaged = path.read_bytes()[:200]
    path.write_bytes(damaged)
    with pytest.raises(ResultFileError, match=r"trial_001/result\.npz: truncated or corrupt"):
        execute_trial(toy_config, 1, tmp_path)
    outcome = run_experiment(toy_config, tmp_path, progress=False)
    assert outcome.completed == [0] and "result.npz: truncated or corrupt" in outcome.failed[1]
    assert path.read_bytes() == damaged  # never recomputed over
    status = read_status(trial_folder(tmp_path, 1))
    assert status["state"] == "failed" and "result.npz" in status["traceback"]


def test_an_error_while_resuming_marks_the_trial_failed(toy_config, tmp_path, monkeypatch):
    _leave_unfinished(monkeypatch, toy_config, tmp_path)
    path = trial_folder(tmp_path, 0) / "checkpoint.pkl"
    path.write_bytes(path.read_bytes()[:100])
    outcome = run_experiment(toy_config, tmp_path, progress=False)
    assert "checkpoint.pkl: truncated or corrupt" in outcome.failed[0]
    status = read_status(trial_folder(tmp_path, 0))
    assert status["state"] == "failed" and "ResultFileError" in status["traceback"]
    assert path.stat().st_size == 100  # the damaged checkpoint is left for inspection


def test_a_changed_option_is_named_in_the_refusal(toy_config, tmp_path, monkeypatch):
    _leave_unfinished(monkeypatch, toy_config, tmp_path)
    with pytest.raises(CheckpointMismatch, match=r"\(samples: 40 -> 41\)"):
        execute_trial(toy_config.replace(samples=41), 0, tmp_path)
    run_experiment(toy_config, tmp_path / "run", progress=False)
    changed = toy_config.replace(samples=50, params={"xi": 0.5})
    with pytest.raises(CheckpointMismatch, match=r"\(params\.xi: 1 -> 0\.5, samples: 40 -> 50\)"):
        run_experiment(changed, tmp_path / "run", progress=False)


def test_a_rerun_with_fewer_trials_hides_no_finished_trial(toy_config, tmp_path):
    from ladips.experiments import load_run

    run_experiment(toy_config.replace(trials=3), tmp_path, progress=False)
    assert run_experiment(toy_config, tmp_path, progress=False).completed == [0, 1]
    assert load_run(tmp_path).trials == [0, 1, 2]
    assert config_of(tmp_path).trials == 3


@pytest.mark.parametrize("every", [0, -1, 1.5])
def test_checkpoint_every_must_be_a_positive_integer(toy_config, tmp_path, every):
    with pytest.raises(ValueError, match="checkpoint_every must be"):
        run_experiment(toy_config, tmp_path, progress=False, checkpoint_every=every)
    with pytest.raises(ValueError, match="checkpoint_every must be"):
        execute_trial(toy_config, 0, tmp_path, checkpoint_every=every)
