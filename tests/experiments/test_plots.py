import numpy as np
import pytest

from ladips._io import TMP_SUFFIX
from ladips.experiments import load_run, plot_runs, run_experiment
from ladips.experiments.plots import plot_curve
from ladips.tasks import PlanarReaching


@pytest.fixture
def reaching_runs(reaching_config, tmp_path):
    runs = []
    for name, alpha in (("a", 0.0), ("b", "ln2")):
        config = reaching_config.replace(params={"alpha": alpha})
        run_experiment(config, tmp_path / name, progress=False)
        runs.append(load_run(tmp_path / name))
    return runs


def test_all_figures_of_overlaid_runs_are_written(reaching_runs, tmp_path):
    paths = plot_runs(reaching_runs, tmp_path / "figures")
    names = {p.name for p in paths}
    for stem in ("trajectories", "best_reward", "diversity", "mean_reward", "active"):
        assert {f"{stem}.png", f"{stem}.svg"} <= names
    for path in paths:
        assert path.stat().st_size > 1000
        assert path.read_bytes()[:4] == b"\x89PNG" or b"<svg" in path.read_bytes()[:500]
    assert not list((tmp_path / "figures").glob(f"*{TMP_SUFFIX}"))


def test_negative_rewards_on_a_log_axis_with_legend(reaching_runs):
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    assert plot_curve(reaching_runs, "best_reward", ax, ylabel="r", scale="log-negative")
    assert ax.get_yscale() == "log" and ax.get_ylabel() == "−(r)"
    assert len(ax.get_legend().get_texts()) == 2
    line = ax.get_lines()[0]
    expected = -reaching_runs[0].stack("best_reward").mean(axis=0)
    np.testing.assert_allclose(line.get_ydata(), expected)
    ax = Figure().add_subplot()
    assert not plot_curve(reaching_runs, "no_such_metric", ax)


def test_toy_runs_without_trajectories_skip_that_figure(toy_config, tmp_path):
    run_experiment(toy_config, tmp_path / "run", progress=False)
    names = {p.name for p in plot_runs([load_run(tmp_path / "run")], tmp_path / "fig")}
    assert "trajectories.png" not in names and "diversity.png" not in names
    assert "best_reward.png" in names
    with pytest.raises(ValueError, match="nothing to plot"):
        plot_runs([], tmp_path)


def test_trajectories_of_a_trial_index(reaching_runs, tmp_path):
    """--trial is a trial index (not a count of finished trials) and must be finished in every run."""
    import shutil

    from matplotlib.figure import Figure

    from ladips.experiments.plots import plot_trajectories

    shutil.rmtree(reaching_runs[0].folder / "trial_000")
    runs = [load_run(r.folder) for r in reaching_runs]
    assert runs[0].trials == [1]
    axes = Figure().subplots(1, 2)
    assert plot_trajectories(runs, axes, trial=1)
    assert "\ntrial 1: " in axes[0].get_title() and "\ntrial 1: " in axes[1].get_title()
    for bad in (0, 2, -1):
        with pytest.raises(ValueError, match=f"has no finished trial {bad} \\(finished: 1\\)"):
            plot_runs(runs, tmp_path / "f", trial=bad)
    assert not (tmp_path / "f").exists()


def test_iqm_curves_are_written_beside_the_mean_ones(reaching_runs, tmp_path):
    paths = plot_runs(reaching_runs, tmp_path / "figures", statistics=("mean", "iqm"))
    names = [p.name for p in paths]
    assert "best_reward_iqm.png" in names and "best_reward.png" in names
    assert names.count("trajectories.png") == 1


def test_policy_reward_curve_of_a_task_that_reports_it(tmp_path):
    from ladips.experiments import ExperimentConfig

    config = ExperimentConfig(
        task="table-tennis", algorithm="ladips", trials=1, iterations=2, components=4
    )
    run_experiment(config, tmp_path / "run", progress=False)
    run = load_run(tmp_path / "run")
    assert run.presentation["reward_axis"] == "linear"
    names = {p.name for p in plot_runs([run], tmp_path / "figures")}
    assert {"policy_reward.png", "trajectories.png", "mean_reward.png"} <= names


def test_trajectory_figure_draws_the_grey_poses() -> None:
    task = PlanarReaching()
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ladips.experiments.plots import plot_trajectories

    rng = np.random.default_rng(2)
    policy = task.initial_policy(2, rng)
    scene = task.scene(policy, rng, n_per_component=3)
    assert scene.poses.shape == (2, 11, 4, 2)
    arrays = {
        "trajectories": scene.paths,
        "scene_outline": scene.outline,
        "scene_targets": scene.targets,
        "scene_target_radius": np.array(scene.target_radius),
        "scene_poses": scene.poses,
        "final_active": np.array([True, True]),
    }

    class _Run:
        label, trials, presentation = "run", [0], {"scene_unit": "m"}
        config = None

        def __init__(self):
            self.arrays = [arrays]

        def has(self, key):
            return key in arrays

        def position(self, trial):
            return 0

    fig, ax = plt.subplots()
    assert plot_trajectories([_Run()], [ax])
    greys = [line for line in ax.lines if line.get_linewidth() == 0.8]
    assert len(greys) == 2 * 11
    plt.close(fig)


def test_curves_of_a_learner_with_varying_batches_are_drawn_over_rollouts(tmp_path):
    """A run with ``rollouts`` (SVSL) puts every run of the figure on the rollouts axis; the
    iterations without evaluation (NaN rows) are left out of the curve."""
    from matplotlib.figure import Figure

    from ladips.experiments import ExperimentConfig, run_experiment
    from ladips.experiments.plots import plot_curve
    from ladips.experiments.results import load_run

    from .conftest import SVSL_TINY

    svsl = ExperimentConfig(
        task="obstacle", algorithm="svsl", params=SVSL_TINY, eval_every=4, trials=1, workers=1
    )
    more = ExperimentConfig(
        task="obstacle", algorithm="more", iterations=3, samples=50, trials=1, workers=1
    )
    runs = []
    for name, config in (("svsl", svsl), ("more", more)):
        run_experiment(config, tmp_path / name, progress=False)
        runs.append(load_run(tmp_path / name))
    np.testing.assert_array_equal(runs[1].rollouts(), [[50, 100, 150]])
    ax = Figure().add_subplot()
    assert plot_curve(runs, "test_success", ax, x="rollouts")
    svsl_line, more_line = ax.get_lines()
    np.testing.assert_array_equal(
        svsl_line.get_xdata(), runs[0].stack("rollouts")[0, [3, 7, 11, 15, 17]]
    )
    np.testing.assert_array_equal(more_line.get_xdata(), [50, 100, 150])  # eval_every = 1
    assert ax.get_xlabel() == "learning rollouts"
