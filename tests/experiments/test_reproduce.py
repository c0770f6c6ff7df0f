import math

import pytest

from ladips.experiments import ExperimentConfig, paper_configs, reproduce


def test_the_papers_reaching_configurations():
    configs = dict(paper_configs("reaching"))
    assert list(configs) == ["hireps", "ladips_ln1", "ladips_ln9.9"]
    hireps, ln1, ln99 = configs.values()
    assert (hireps.params["epsilon"], hireps.params["kappa"]) == (0.5, 0.98)
    assert ln1.params["alpha"] == 0.0
    assert ln99.params["alpha"] == pytest.approx(math.log(9.9))
    for config in configs.values():
        assert (config.components, config.trials, config.iterations, config.samples) == (
            10,
            20,
            100,
            500,
        )
    assert ln99.params["xi"] == 1.0 and ln99.params["epsilon"] == 0.5 and ln99.params["h"] == 2.0
    assert all(c.trials == 3 for _, c in paper_configs("reaching", trials=3))
    with pytest.raises(ValueError, match="task must be one of"):
        paper_configs("juggling")
    with pytest.raises(ValueError, match="task must be one of"):
        paper_configs("quadratic")  # registered, but without the paper's configurations


def test_the_configurations_come_from_the_tasks_registration():
    from ladips.experiments import TASKS
    from ladips.experiments.reproduce import paper_tasks

    assert "reaching" in paper_tasks() and "quadratic" not in paper_tasks()
    assert [name for name, _ in TASKS["reaching"].paper] == [
        name for name, _ in paper_configs("reaching")
    ]


def test_tiny_reproduction_writes_figures_and_table(tmp_path):
    result = reproduce(
        "reaching",
        tmp_path,
        command="ladips reproduce reaching --trials 2",
        progress=False,
        trials=2,
        iterations=2,
        samples=50,
        workers=1,
    )
    assert all(o.completed == [0, 1] and not o.failed for o in result.outcomes)
    names = {p.name for p in result.figures}
    assert {"trajectories.png", "best_reward.svg", "diversity.png", "best_reward_iqm.png"} <= names
    text, per_trial = result.table.read_text().split("## Budget")[0].split("## Per trial")
    assert "ladips reproduce reaching --trials 2" in text
    assert len([line for line in per_trial.splitlines() if line.startswith("| ")]) == 1 + 3 * 2
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    assert len(rows) == 1 + 3  # header + one row per configuration
    assert "HiREPS" in rows[1] and "α=ln 1" in rows[2] and "α=ln 9.9" in rows[3]
    assert "n/a" not in text and "(of 6)" in rows[0]
    # the reaching columns come from the task (ReportsSummary), not from the runner
    assert "| diversity distance | points covered ≤ 0.1 m (of 6) | active sub-policies |" in rows[0]


@pytest.mark.slow
def test_reproduction_shows_the_papers_qualitative_result(tmp_path):
    """4 trials of each configuration at full size (~1.5 min on 2 cores); the default suite's short
    form is test_tiny_reproduction_writes_figures_and_table."""
    import numpy as np

    from ladips.experiments import load_run

    result = reproduce("reaching", tmp_path, progress=False, trials=4, workers=0)
    runs = {o.folder.name: load_run(o.folder) for o in result.outcomes}
    best = runs["ladips_ln1"].stack("best_reward")[:, -1]
    assert np.sum(best > -0.01) >= 3
    diversity = {name: run.stack("diversity")[:, -1].mean() for name, run in runs.items()}
    assert diversity["ladips_ln9.9"] < 0.6 < min(diversity["hireps"], diversity["ladips_ln1"])


def test_the_papers_table_tennis_configurations():
    configs = dict(paper_configs("table-tennis"))
    assert list(configs) == ["hireps", "ladips"]
    hireps, ladips = configs.values()
    assert (hireps.params["epsilon"], hireps.params["kappa"]) == (0.5, 0.98)
    assert (ladips.params["xi"], ladips.params["epsilon"], ladips.params["h"]) == (0.5, 0.01, 3.0)
    assert ladips.params["alpha"] == pytest.approx(math.log(3.0))
    for config in configs.values():
        budget = (config.components, config.trials, config.iterations, config.samples)
        assert budget == (8, 10, 100, 50) and config.max_samples == 1000


def test_tiny_table_tennis_reproduction(tmp_path):
    """`ladips reproduce table-tennis` end to end on a tiny budget: Fig. 2 right (mean and IQM),
    the table with the task's columns and a row per trial, Fig. 3 and the GIF per configuration."""
    from ladips.cli.main import main

    args = "reproduce table-tennis --trials 2 --iterations 2 --workers 1 --no-progress --out"
    code = main([*args.split(), str(tmp_path)])
    assert code == 0
    figures = {p.name for p in (tmp_path / "figures").iterdir()}
    assert {"policy_reward.png", "policy_reward_iqm.png", "trajectories.png"} <= figures
    for name in ("hireps", "ladips"):
        assert {f"{name}_strokes.png", f"{name}_strokes.gif"} <= figures
    text = (tmp_path / "results.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    assert "landing rate" in rows[0] and "0.2 m of centre" in rows[0]  # the column the task names
    assert "targets reached (of 3)" in rows[0] and "n/a" not in text
    assert "## Per trial" in text and len(rows) == 1 + 2 + 1 + 2 * 2 + 1 + 2  # and the budget


def test_a_cells_interval_does_not_depend_on_the_other_columns(reaching_runs_with_summary):
    """Each cell of the results table resamples with its own seed: a column added to the table (a
    new summary metric) leaves every other cell as it was."""
    from ladips.experiments.reproduce import results_table

    runs = reaching_runs_with_summary
    full = results_table(runs)
    for run in runs:
        for meta in run.meta:
            meta["presentation"]["summary"] = meta["presentation"]["summary"][1:]
    fewer = results_table(runs)

    def cells(table):
        return [line.split(" | ") for line in table.splitlines()[2:]]

    for a, b in zip(cells(full), cells(fewer), strict=True):
        assert len(b) == len(a) - 1 and b == [*a[:4], *a[5:]]


@pytest.fixture
def reaching_runs_with_summary(reaching_config, tmp_path):
    from ladips.experiments import load_run, run_experiment

    runs = []
    for name, alpha in (("a", 0.0), ("b", "ln2")):
        config = reaching_config.replace(params={"alpha": alpha}, trials=3)
        run_experiment(config, tmp_path / name, progress=False)
        runs.append(load_run(tmp_path / name))
    assert len(runs[0].presentation["summary"]) >= 2
    return runs


def test_the_svsl_obstacle_comparison_of_issue_17():
    import math

    from ladips.experiments.reproduce import paper_task, paper_tasks

    assert "svsl-obstacle" in paper_tasks() and paper_task("svsl-obstacle") == "obstacle"
    configs = dict(paper_configs("svsl-obstacle"))
    assert sorted(configs) == ["hireps", "ladips", "more", "svsl", "svsl-authors"]
    svsl, authors = configs["svsl"], configs["svsl-authors"]
    assert (svsl.algorithm, svsl.components, svsl.params["n_additions"]) == ("svsl", 1, 27)
    assert svsl.iterations == 28 * 250 + 100 and svsl.eval_every == 250
    assert (svsl.params["start_candidates"], svsl.params["beta"]) == (1000, 0.2)
    assert (authors.params["n_additions"], authors.params["start_candidates"]) == (20, 0)
    assert (authors.params["beta"], authors.params["iterations_per_component"]) == (1.0, 350)
    # the task's SVSL defaults are the comparison's: `ladips run obstacle --algo svsl` runs it
    assert ExperimentConfig(task="obstacle", algorithm="svsl").params == svsl.params
    assert authors.iterations == 21 * 350 + 100
    for name in ("ladips", "hireps", "more"):
        c = configs[name]
        assert (c.iterations, c.samples, c.trials) == (1550, 500, 5)  # 775k rollouts
    assert configs["ladips"].components == configs["hireps"].components == 10
    ladips = configs["ladips"].params
    assert (ladips["xi"], ladips["h"]) == (0.3, 0.5)
    assert math.isclose(ladips["alpha"], 0.5 * math.log(10))
    assert configs["more"].params["xi"] == 0.1
    # budget overrides shorten the others; SVSL's schedule fixes its own length
    short = dict(paper_configs("svsl-obstacle", trials=1, iterations=7, samples=60))
    assert short["svsl"].iterations == svsl.iterations and short["svsl"].trials == 1
    assert (short["hireps"].iterations, short["hireps"].samples) == (7, 60)


def test_the_svsl_table_tennis_comparison_of_issue_17():
    import math

    from ladips.experiments.reproduce import paper_task

    assert paper_task("svsl-table-tennis") == "table-tennis-arrival"
    configs = dict(paper_configs("svsl-table-tennis"))
    assert list(configs) == ["svsl", "ladips", "hireps", "ladips-paper", "hireps-paper"]
    svsl = configs["svsl"]
    assert (svsl.params["n_additions"], svsl.params["iterations_per_component"]) == (7, 100)
    assert (svsl.params["remove_threshold"], svsl.params["beta"]) == (0.0, 0.2)
    assert svsl.params["expert_kl"] == 0.05
    assert svsl.iterations == 8 * 100 + 50 and svsl.trials == 5
    assert ExperimentConfig(task="table-tennis-arrival", algorithm="svsl").params == svsl.params
    for name, samples in (("ladips", 500), ("hireps", 500), ("ladips-paper", 50)):
        c = configs[name]
        assert (c.iterations, c.samples, c.max_samples, c.components) == (100, samples, 1000, 8)
    assert math.isclose(configs["ladips"].params["alpha"], math.log(3))
    # a budget override replaces a configuration's own samples
    short = dict(paper_configs("svsl-table-tennis", samples=60, iterations=3))
    assert (short["ladips"].samples, short["ladips"].iterations) == (60, 3)
    assert short["svsl"].iterations == svsl.iterations


def test_svsl_on_the_velocity_table_tennis_names_the_arrival_task():
    from ladips.experiments.trial import run_trial

    params = {"n_additions": 0, "iterations_per_component": 1, "weight_iterations": 0}
    config = ExperimentConfig(task="table-tennis", algorithm="svsl", params=params)
    with pytest.raises(ValueError, match=r"initial_local_experts.*table-tennis-arrival"):
        run_trial(config, 0)


@pytest.fixture
def tiny_obstacle_comparison():
    """The svsl-obstacle configurations with a tiny SVSL schedule, as 'tiny-obstacle'."""
    from ladips.experiments.registry import TASKS, register_task
    from ladips.tasks import PlanarObstacle

    from .conftest import SVSL_TINY

    entry = TASKS["obstacle"]
    paper = tuple(
        (name, {**fields, "params": SVSL_TINY, "eval_every": 6} if name == "svsl" else fields)
        for name, fields in entry.paper
        if name in ("svsl", "hireps")
    )
    register_task(
        "tiny-obstacle",
        PlanarObstacle,
        options=(),
        budget={**entry.budget, "components": 2},
        paper=paper,
        paper_name="tiny-svsl-obstacle",
    )
    yield "tiny-svsl-obstacle"
    TASKS.unregister("tiny-obstacle")


def _tiny_comparison(name, out):
    return reproduce(name, out, progress=False, trials=2, iterations=4, samples=60, workers=1)


@pytest.mark.slow
def test_a_tiny_svsl_obstacle_comparison_writes_its_table_and_figures(
    tiny_obstacle_comparison, tmp_path
):
    """With all its figures (6 curves as mean and IQM, PNG and SVG, and the task's 2 pictures: 26
    files, 6 to 20 s); the default suite's short form,
    test_a_tiny_svsl_obstacle_comparison_writes_its_table_and_some_figures, draws 2 of the curves."""
    result = _tiny_comparison(tiny_obstacle_comparison, tmp_path)
    _check_tiny_comparison(result)
    names = {p.name for p in result.figures}
    assert {"test_success.png", "test_reward.svg", "tell_K.png", "test_success_iqm.png"} <= names
    _check_images(result.figures)


def test_a_tiny_svsl_obstacle_comparison_writes_its_table_and_some_figures(
    tiny_obstacle_comparison, tmp_path, monkeypatch
):
    """The real figures of two curves (of the 6 the runs have): the success rate, drawn for both
    runs, and K, which only SVSL records; each as mean and IQM, PNG and SVG, and the task's
    picture of each run's final policy (3 to 8 s: each curve costs 1 to 2 s)."""
    import ladips.experiments.plots as plots

    curves = {key: plots.CURVES[key] for key in ("test_success", "tell_K")}
    monkeypatch.setattr(plots, "CURVES", curves)
    result = _tiny_comparison(tiny_obstacle_comparison, tmp_path)
    _check_tiny_comparison(result)
    stems = [f"{key}{suffix}" for suffix in ("", "_iqm") for key in curves]
    expected = [f"{stem}.{fmt}" for stem in stems for fmt in ("png", "svg")]
    expected += ["svsl_obstacle.png", "hireps_obstacle.png"]
    assert [p.name for p in result.figures] == expected
    assert all(p.parent == tmp_path / "figures" for p in result.figures)
    _check_images(result.figures)


def _check_images(paths):
    """Each PNG an image of at least 300 × 300 pixels on which something was drawn in colour (the
    curves, the task's scene: an empty figure with axes and labels has only greys), each SVG an
    SVG document."""
    import numpy as np
    from matplotlib.image import imread

    for path in paths:
        assert path.is_file(), path
        if path.suffix == ".png":
            image = imread(path)
            assert image.ndim == 3 and min(image.shape[:2]) >= 300, (path.name, image.shape)
            rgb = image[..., :3]
            coloured = int(np.sum(rgb.max(axis=2) - rgb.min(axis=2) > 0.2))
            assert coloured >= 500, (path.name, coloured)  # 2,000 to 7,000 here
        else:
            text = path.read_text()
            assert text.startswith("<?xml") and text.rstrip().endswith("</svg>"), path.name


def _check_tiny_comparison(result):
    assert all(o.completed == [0, 1] and not o.failed for o in result.outcomes)
    text = result.table.read_text()
    assert "budgets under *Budget*" in text
    rows = [line for line in text.split("## Per trial")[0].splitlines() if line.startswith("| ")]
    assert "| success rate [%] | test reward | final K |" in rows[0]
    assert rows[1].startswith("| SVSL | 2 |") and rows[2].startswith("| HiREPS | 2 |")
    budget = text.split("## Budget")[1]
    assert "| SVSL | 1 | 18 |" in budget and "| HiREPS | 2 | 4 | 240 [240, 240] |" in budget
