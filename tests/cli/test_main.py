import json
import subprocess
import sys

import numpy as np
import pytest

from ladips.cli import main

TINY = [
    "--iterations",
    "2",
    "--samples",
    "50",
    "--trials",
    "2",
    "--components",
    "3",
    "--eval-samples",
    "3",
    "--workers",
    "1",
    "--no-progress",
]


def test_run_writes_its_files_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        main(["run", "reaching", "--algo", "ladips", "--alpha", "ln2", *TINY, "--out", str(out)])
        == 0
    )
    stdout = capsys.readouterr().out
    assert "2/2 trials completed" in stdout
    for index in (0, 1):
        meta = json.loads((out / f"trial_{index:03d}" / "result.json").read_text())
        assert meta["config"]["params"]["alpha"] == pytest.approx(0.6931471805599453)
    for stem in ("trajectories", "best_reward", "diversity"):
        assert (out / "figures" / f"{stem}.png").exists()
        assert (out / "figures" / f"{stem}.svg").exists()
    # the same command again resumes: nothing to do, same files
    before = (out / "trial_000" / "result.npz").read_bytes()
    assert main(["run", "reaching", "--alpha", "ln2", *TINY, "--out", str(out), "--no-plot"]) == 0
    assert (out / "trial_000" / "result.npz").read_bytes() == before
    # plotting two folders overlays them
    assert (
        main(
            [
                "run",
                "reaching",
                "--algo",
                "hireps",
                *TINY,
                "--out",
                str(tmp_path / "h"),
                "--no-plot",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["plot", str(out), str(tmp_path / "h"), "--out", str(tmp_path / "both")]) == 0
    assert (tmp_path / "both" / "best_reward.svg").exists()


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["run", "reaching", "--iterations", "x"], "expected an integer"),
        (["run", "reaching", "--alpha", "ln11"], "alpha must be in [0, ln K]"),
        (["run", "reaching", "--alpha", "lnx"], "alpha: cannot parse"),
        (["run", "reaching", "--algo", "hireps", "--xi", "1"], "--xi does not apply"),
        (["run", "reaching", "--samples", "1"], "samples must be ≥ 2"),
        (["run", "reaching", "--epsilon", "-1"], "epsilon must be in (0, inf), got -1.0"),
        (
            ["run", "quadratic", "--tracking", "ideal"],
            "--tracking does not apply to task quadratic (its options: --dim-theta, --dim-context)",
        ),
        (["run", "quadratic", "--dim-theta", "x"], "--dim-theta: expected an integer, got 'x'"),
        (["run", "reachin"], "unknown task 'reachin' (did you mean 'reaching'?)"),
        (["run", "reaching", "--algo", "lapids"], "unknown learner 'lapids' (did you mean"),
        (["run", "nowhere.at.all:Task"], "cannot import 'nowhere.at.all'"),
        (["run", "reaching", "--algo", "more", "-K", "3"], "components must be 1"),
        (["run", "reaching", "--bogus"], "ladips run: error: unrecognized arguments: --bogus"),
        (
            ["run", "quadratic", "--iteratons", "3"],
            "ladips run: error: unrecognized arguments: --iteratons 3 (did you mean --iterations?)",
        ),
        (
            ["reproduce", "reaching", "--sampels=3"],
            "ladips reproduce: error: unrecognized arguments: --sampels=3 (did you mean --samples?)",
        ),
        (["run", "quadratic", "--checkpoint-every", "0"], "--checkpoint-every: must be ≥ 1, got 0"),
        (["reproduce", "reaching", "--checkpoint-every", "-2"], "must be ≥ 1, got -2"),
        (["plot", "somewhere", "--trial", "-1"], "--trial: must be a trial index ≥ 0, got -1"),
        (["frobnicate"], "invalid choice"),
        (["plot", "/nonexistent/run"], "is not a run folder"),
        (["reproduce", "reaching", "--trials", "0"], "trials must be ≥ 1"),
        (["run", "quadratic", "--rollout-workers", "0"], "--rollout-workers: must be ≥ 1, got 0"),
        (["sweep", "x.toml", "--rollout-workers", "two"], "--rollout-workers: expected an integer"),
    ],
)
def test_argument_errors_exit_2_with_one_line(argv, match, capsys):
    assert main(argv) == 2  # returned, not raised: argparse's SystemExit is caught
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert match in err and "Traceback" not in err


def test_a_folder_of_another_configuration_is_refused(tmp_path, capsys):
    out = str(tmp_path / "run")
    assert main(["run", "quadratic", *TINY, "--out", out, "--no-plot"]) == 0
    assert "1 trial at a time × 1 rollout worker each" in capsys.readouterr().err
    assert main(["run", "quadratic", *TINY, "--seed", "3", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and "--restart" in err and err.count("\n") == 1
    assert (
        main(["run", "quadratic", *TINY, "--seed", "3", "--out", out, "--restart", "--no-plot"])
        == 0
    )


@pytest.mark.parametrize("command", [[], ["run"], ["plot"], ["table"], ["reproduce"]])
def test_help_of_every_command(command, capsys):
    assert main([*command, "--help"]) == 0
    assert "usage: ladips" in capsys.readouterr().out


def test_main_returns_2_on_bad_arguments_and_never_raises_systemexit(capsys):
    """main() is documented to return the exit status: argparse's SystemExit(2) is caught, its
    message stays on stderr."""
    assert main(["run", "reaching", "--iterations", "x"]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("ladips run: error: argument --iterations: expected an integer")
    assert not captured.out
    assert main([]) == 2
    assert "the following arguments are required" in capsys.readouterr().err
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("ladips ")


def test_reproduce_end_to_end_with_tiny_numbers(tmp_path, capsys):
    out = tmp_path / "paper"
    assert (
        main(
            [
                "reproduce",
                "reaching",
                "--trials",
                "2",
                "--iterations",
                "2",
                "--samples",
                "50",
                "--workers",
                "1",
                "--no-progress",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    stdout = capsys.readouterr().out
    assert "| HiREPS |" in stdout
    table = (out / "results.md").read_text()
    assert "ladips reproduce reaching --trials 2" in table
    # one summary row per configuration (2 trials each), then one row per trial
    assert table.count("| LaDiPS α=ln 1 | 2 |") == table.count("| LaDiPS α=ln 9.9 | 2 |") == 1
    assert table.count("| LaDiPS") == 2 + 2 * 2 + 2  # and a row each in the budget table
    for stem in ("trajectories", "best_reward", "diversity"):
        assert (out / "figures" / f"{stem}.png").exists()
    assert sorted(p.name for p in out.iterdir()) == [
        "figures",
        "hireps",
        "ladips_ln1",
        "ladips_ln9.9",
        "results.md",
    ]


def test_python_dash_m_and_version():
    done = subprocess.run(
        [sys.executable, "-m", "ladips", "--version"], capture_output=True, text=True, check=True
    )
    assert done.stdout.startswith("ladips ")
    bad = subprocess.run(
        [sys.executable, "-m", "ladips", "run", "reaching", "--alpha", "ln99"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and not bad.stdout


def test_plot_of_a_trial_that_is_not_finished_exits_2(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "quadratic", *TINY, "--out", str(out), "--no-plot"]) == 0
    capsys.readouterr()
    assert main(["plot", str(out), "--trial", "99", "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--trial 99:" in err and "finished: 0, 1" in err
    assert not (tmp_path / "f").exists()
    assert main(["plot", str(out), "--trial", "1", "--out", str(tmp_path / "f")]) == 0


def _one_line_error(capsys, *fragments):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err


def test_a_folder_that_cannot_be_written_is_one_line_exit_1(tmp_path, capsys, monkeypatch):
    existing = tmp_path / "a_file"
    existing.write_text("not a folder")
    assert main(["run", "quadratic", *TINY, "--out", str(existing)]) == 1
    _one_line_error(capsys, "ladips run: error: ", str(existing))
    assert main(["run", "quadratic", *TINY, "--out", "/proc/ladips-test/run"]) == 1
    _one_line_error(capsys, "ladips run: error: /proc/ladips-test")

    import ladips.experiments.plots as plots

    out = tmp_path / "run"
    assert main(["run", "quadratic", *TINY, "--out", str(out), "--no-plot"]) == 0
    capsys.readouterr()

    def full(path, fig, **savefig):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(plots, "atomic_write_figure", full)
    assert main(["plot", str(out)]) == 1
    _one_line_error(capsys, "ladips plot: error: ", "figures/best_reward.png", "No space left")


def test_a_corrupt_result_file_is_reported_not_recomputed(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "quadratic", *TINY, "--out", str(out), "--no-plot"]) == 0
    capsys.readouterr()
    path = out / "trial_000" / "result.npz"
    path.write_bytes(path.read_bytes()[:300])
    assert main(["run", "quadratic", *TINY, "--out", str(out), "--no-plot"]) == 1
    captured = capsys.readouterr()
    assert "1/2 trials completed" in captured.out
    assert "trial 0 failed: ResultFileError:" in captured.err and str(path) in captured.err
    assert "traceback in" in captured.err  # and it is there:
    assert (
        "ResultFileError"
        in json.loads((out / "trial_000" / "status.json").read_text())["traceback"]
    )


def test_a_run_that_learns_nothing_is_warned_about(tmp_path, capsys):
    """2 rollouts for K = 10 sub-policies: every update is starved, which must not pass silently."""
    out = tmp_path / "paper"
    argv = ["reproduce", "reaching", "--trials", "1", "--iterations", "2", "--samples", "2"]
    argv += ["--tracking", "ideal", "--workers", "1", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert err.count("ladips reproduce: warning: ") == 3, err
    assert "nothing was learned: every sub-policy update was starved" in err
    assert "2 samples per iteration are too few for K = 10" in err
    table = (out / "results.md").read_text()
    assert table.count("**Note:**") == 3 and "nothing was learned" in table
    run = ["run", "quadratic", *TINY, "--no-plot"]
    assert main([*run, "--out", str(tmp_path / "q")]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main([*run, "--min-ess", "1e6", "--out", str(tmp_path / "q8")]) == 0
    assert "ladips run: warning: " in capsys.readouterr().err


def test_max_samples_auto_runs_end_to_end(tmp_path, capsys):
    out = tmp_path / "auto"
    argv = ["run", "reaching", "--max-samples", "auto", "--tracking", "ideal", *TINY]
    assert main([*argv, "--no-plot", "--out", str(out)]) == 0
    assert json.loads((out / "run.json").read_text())["config"]["max_samples"] == "auto"
    assert "2/2 trials completed" in capsys.readouterr().out
    assert main(["run", "reaching", "--max-samples", "some", *TINY, "--out", str(out)]) == 2
    assert "max_samples must be an integer ≥ 0 or 'auto'" in capsys.readouterr().err


def test_a_renamed_option_is_refused_naming_the_new_one(capsys, monkeypatch):
    from ladips.cli import parser

    monkeypatch.setattr(parser, "RENAMED_OPTIONS", {"--old-tracking": "--tracking"})
    assert main(["run", "reaching", "--old-tracking", "ideal", *TINY]) == 2
    err = capsys.readouterr().err
    assert "ladips run: error: --old-tracking was renamed --tracking" in err
    assert len(err.strip().splitlines()) == 1


def _reaching_has_physics() -> bool:
    import inspect

    from ladips.tasks import PlanarReaching

    return "physics" in inspect.signature(PlanarReaching).parameters


@pytest.mark.skipif(_reaching_has_physics(), reason="the tasks still take physics=")
@pytest.mark.parametrize("command", [["run", "reaching"], ["run", "table-tennis"]])
def test_physics_is_refused_naming_simulator(command, capsys):
    assert main([*command, "--physics", "mujoco", *TINY]) == 2
    assert "--physics was renamed --simulator" in capsys.readouterr().err
    assert main(["reproduce", "reaching", "--physics=mujoco"]) == 2
    assert "--physics was renamed --simulator" in capsys.readouterr().err


def test_each_learner_has_its_own_help_text(capsys):
    assert main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    gating = "ε, bound on the expected KL of the gating update [ladips: default 0.5, in (0, inf)]"
    reweighting = "ε, bound on the KL of the sample reweighting [hireps, creps: default 0.5"
    assert f"{gating}; {reweighting}" in text


def test_run_with_rollout_workers_and_tensorboard_says_how_it_shares_the_cores(tmp_path, capsys):
    pytest.importorskip("tensorboardX")
    tiny = ["quadratic", *TINY, "--no-plot"]
    assert main(["run", *tiny, "--out", str(tmp_path / "serial")]) == 0
    capsys.readouterr()
    argv = ["run", *tiny, "--rollout-workers", "2", "--tensorboard", "--out", str(tmp_path / "rw")]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "ladips run: 1 trial at a time × 2 rollout workers each on" in err
    for index in (0, 1):
        trial = f"trial_{index:03d}"
        assert (tmp_path / "rw" / trial / "result.npz").read_bytes() == (
            tmp_path / "serial" / trial / "result.npz"
        ).read_bytes()
        assert any((tmp_path / "rw" / "tensorboard" / trial).iterdir())
    assert not (tmp_path / "serial" / "tensorboard").exists()


@pytest.mark.parametrize("command", ["reproduce", "sweep"])
def test_reproduce_and_sweep_pass_rollout_workers_and_tensorboard_on(
    command, tmp_path, monkeypatch
):
    import importlib

    from ladips.experiments import runner

    reproduce = importlib.import_module("ladips.experiments.reproduce")
    sweep = importlib.import_module("ladips.experiments.sweep")
    seen = {}

    def fake_run_experiments(experiments, **kwargs):
        seen["rollout_workers"] = {c.rollout_workers for c, _ in experiments}
        seen["kwargs"] = {k: kwargs.get(k) for k in ("rollout_workers", "tensorboard")}
        seen["defaults"] = dict(runner._RUN_OPTIONS.get())
        return []

    monkeypatch.setattr(reproduce, "run_experiments", fake_run_experiments)
    monkeypatch.setattr(sweep, "run_experiments", fake_run_experiments)
    flags = ["--rollout-workers", "3", "--tensorboard", "--out", str(tmp_path / "out")]
    if command == "reproduce":
        assert main(["reproduce", "reaching", "--trials", "1", *flags]) == 0
        assert seen["rollout_workers"] == {3}  # the configurations' field
        assert seen["defaults"]["tensorboard"] is True and callable(seen["defaults"]["announce"])
    else:
        spec = tmp_path / "s.json"
        base = {"task": "quadratic", "trials": 1, "iterations": 2}
        spec.write_text(json.dumps({"base": base, "grid": {"xi": [1.0, 2.0]}}))
        assert main(["sweep", str(spec), "--no-plot", *flags]) == 0
        assert seen["kwargs"] == {"rollout_workers": 3, "tensorboard": True}


def test_run_table_tennis_with_svsl_keeps_each_components_stroke(tmp_path, capsys):
    """SVSL on table tennis (the arrival-offset task): the final components' groups (strokes) are
    their indices mod 2, and the velocity task is refused with the arrival task's name."""
    out = tmp_path / "svsl_tt"
    argv = ["run", "table-tennis-arrival", "--algo", "svsl", "--n-additions", "2"]
    argv += ["--iterations-per-component", "3", "--weight-iterations", "1", "--eval-every", "4"]
    argv += ["--trials", "1", "--workers", "1", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    assert "SVSL: 1/1 trials completed" in capsys.readouterr().out
    with np.load(out / "trial_000" / "result.npz") as arrays:
        np.testing.assert_array_equal(arrays["policy_groups"], [0, 1, 0])
        assert np.isfinite(arrays["policy_reward"][-1])
    argv = ["run", "table-tennis", "--algo", "svsl", "--trials", "1", "--workers", "1"]
    assert main([*argv, "--no-progress", "--out", str(tmp_path / "v")]) == 2
    assert "table-tennis-arrival" in capsys.readouterr().err


def test_run_obstacle_with_svsl_and_a_tiny_schedule(tmp_path, capsys):
    """A learner that chooses its contexts from the command line: its schedule from its flags."""
    out = tmp_path / "svsl"
    argv = ["run", "obstacle", "--algo", "svsl", "--n-additions", "1"]
    argv += ["--iterations-per-component", "4", "--weight-iterations", "2", "--eval-every", "3"]
    argv += ["--trials", "1", "--workers", "1", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    assert "SVSL: 1/1 trials completed" in capsys.readouterr().out
    config = json.loads((out / "run.json").read_text())["config"]
    assert (config["iterations"], config["components"], config["eval_every"]) == (10, 1, 3)
    for stem in ("test_reward", "test_success", "tell_K"):
        assert (out / "figures" / f"{stem}.png").exists()
    # its length is its schedule: a different --iterations is refused in one line
    assert main([*argv[:-2], "--iterations", "5", "--out", str(tmp_path / "x")]) == 2
    assert "iterations: the trials of svsl last its schedule of 10" in capsys.readouterr().err
