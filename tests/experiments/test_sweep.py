"""Sweep files, running a sweep (resumable) and its figures, on the local backend."""

from __future__ import annotations

import json

import pytest

from ladips.cli.main import main
from ladips.experiments.config import ConfigError
from ladips.experiments.plots import plot_sweep
from ladips.experiments.sweep import load_sweep, load_sweep_results, run_sweep, sweep_from_dict

BASE = {
    "task": "reaching",
    "trials": 2,
    "iterations": 2,
    "samples": 60,
    "seed": 3,
    "task_options": {"tracking": "ideal"},
}

TOML = """
out = "runs/x"
[base]
task = "reaching"
trials = 2
iterations = 2
samples = 60
seed = 3
task_options = { tracking = "ideal" }
[grid]
alpha = ["ln1", "ln3"]
components = [2, 4]
"""


def test_a_toml_grid_is_the_product_without_the_combinations_the_learner_refuses(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(TOML)
    sweep = load_sweep(spec)
    assert sweep.axes == ["alpha", "components"]
    assert [p.name for p in sweep.points] == [
        "alpha=ln1_components=2",
        "alpha=ln1_components=4",
        "alpha=ln3_components=4",
    ]
    assert [values for values, _ in sweep.invalid] == [{"alpha": "ln3", "components": 2}]
    assert "ln K" in sweep.invalid[0][1]
    point = sweep.points[2]
    assert point.config.components == 4 and point.config.params["alpha"] == pytest.approx(
        1.0986, 1e-4
    )
    assert point.config.label == "α=ln 3, K=4" and str(sweep.out) == "runs/x"


def test_a_json_list_of_points_and_dotted_names(tmp_path):
    spec = tmp_path / "s.json"
    data = {"base": BASE, "points": [{"params.xi": 1.0}, {"params.xi": 2.0, "samples": 80}]}
    spec.write_text(json.dumps(data))
    sweep = load_sweep(spec)
    assert [p.name for p in sweep.points] == ["xi=1", "xi=2_samples=80"]
    assert sweep.points[1].config.samples == 80 and sweep.out.name == "sweep_s"


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"base": BASE, "grid": {"alpah": ["ln1"]}}, "did you mean 'alpha'"),
        ({"base": BASE, "grid": {"alpha": []}}, "non-empty list"),
        ({"base": BASE, "gird": {}}, "did you mean 'grid'"),
        ({"base": BASE, "grid": {"alpha": ["ln20"]}, "skip_invalid": False}, "ln K"),
        ({"base": {**BASE, "components": 2}, "grid": {"alpha": ["ln9"]}}, "no valid"),
    ],
)
def test_bad_sweep_files_are_refused_naming_the_problem(data, message):
    with pytest.raises(ConfigError, match=message):
        sweep_from_dict(data)


def test_a_sweep_runs_resumes_and_draws_its_figures(tmp_path):
    sweep = sweep_from_dict({"base": BASE, "grid": {"alpha": ["ln1", "ln2"]}})
    first = run_sweep(sweep, tmp_path, workers=1, progress=False)
    assert (first.completed, first.skipped, first.failed) == (4, 0, {})
    again = run_sweep(sweep, tmp_path, workers=1, progress=False)
    assert (again.completed, again.skipped) == (4, 4)
    axes, runs = load_sweep_results(tmp_path)
    assert axes == ["alpha"] and [v for v, _ in runs] == [{"alpha": "ln1"}, {"alpha": "ln2"}]
    names = {p.name for p in plot_sweep(tmp_path)}
    assert {"qd_map.png", "sweep_best_reward_vs_alpha.png", "sweep_diversity_vs_alpha.svg"} <= names


def test_the_command_line_runs_a_sweep_and_plots_it(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(TOML.replace('out = "runs/x"', f'out = "{tmp_path / "out"}"'))
    assert main(["sweep", str(spec), "--workers", "1", "--no-progress", "--no-plot"]) == 0
    captured = capsys.readouterr()
    assert "6 trials completed (0 were complete before), 0 failed" in captured.out
    assert "skipped alpha=ln3, components=2" in captured.err
    assert main(["plot", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "figures" / "qd_map.png").is_file()
    assert main(["sweep", str(spec), "--address", "x:1", "--no-progress"]) == 2


def test_a_sweep_takes_max_samples_as_an_integer_or_auto():
    sweep = sweep_from_dict({"base": BASE, "grid": {"max_samples": ["auto", 0, "120"]}})
    assert [p.config.max_samples for p in sweep.points] == ["auto", 0, 120]
    assert [p.name for p in sweep.points] == [
        "max_samples=auto",
        "max_samples=0",
        "max_samples=120",
    ]
    with pytest.raises(ConfigError, match="max_samples must be 0 \\(no reuse\\), 'auto' or ≥"):
        sweep_from_dict({"base": BASE, "grid": {"max_samples": [30]}, "skip_invalid": False})


def test_a_sweep_over_svsls_schedule_derives_each_points_length(tmp_path):
    """A learner that chooses its contexts in a sweep: every point's iterations follow its own
    schedule."""
    from ladips.experiments.results import load_run

    from .conftest import SVSL_TINY

    sweep = sweep_from_dict(
        {
            "base": {
                "task": "obstacle",
                "algorithm": "svsl",
                "params": SVSL_TINY,
                "trials": 1,
                "eval_every": 4,
                "workers": 1,
            },
            "grid": {"n_additions": [1, 2]},
        }
    )
    outcome = run_sweep(sweep, tmp_path, progress=False)
    assert (outcome.completed, outcome.failed) == (2, {})
    lengths = [load_run(tmp_path / p.name).stack("tell_K").shape[1] for p in sweep.points]
    assert lengths == [2 * 5 + 3, 3 * 5 + 3]
