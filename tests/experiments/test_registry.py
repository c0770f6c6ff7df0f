import pickle
from typing import Literal

import numpy as np
import pytest

import ladips
from ladips.cli import main
from ladips.experiments import ALGORITHMS, TASKS, ConfigError, ExperimentConfig, run_trial
from ladips.experiments.registry import (
    DEFAULT_BUDGET,
    RegistryError,
    import_object,
    register_learner,
    register_task,
)


class Line:
    """A task without any optional protocol, defined here (module level: picklable)."""

    dim_context, dim_theta = 1, 1

    def __init__(self, slope: int = 2, name: str = "a", noise: float = 0.0) -> None:
        self.slope = slope

    def sample_contexts(self, n, rng):
        return rng.uniform(-1, 1, size=(n, 1))

    def evaluate(self, contexts, thetas, components=None):
        return -((thetas - self.slope * contexts) ** 2)[:, 0] + 5.0  # positive rewards

    def initial_policy(self, K, rng):
        return ladips.GaussianMixturePolicy.from_means(
            rng.standard_normal((K, 1)), np.eye(1), dim_context=1
        )


@pytest.fixture
def line():
    register_task("line", Line, choices={"name": ("a", "b")}, budget={"iterations": 3})
    yield
    TASKS.unregister("line")


def test_the_package_registers_only_what_exists():
    assert {"reaching", "quadratic", "four-optima"} <= set(TASKS)
    assert ("table-tennis" in TASKS) == isinstance(getattr(ladips.tasks, "TableTennis", None), type)
    assert set(ALGORITHMS) == {"ladips", "more", "hireps", "creps", "svsl"}
    assert ALGORITHMS["svsl"].policy == "local_experts" and "obstacle" in TASKS
    assert ALGORITHMS["more"].flat and not ALGORITHMS["ladips"].flat
    assert TASKS["reaching"].load() is ladips.tasks.PlanarReaching


def test_import_paths(line):
    assert import_object("ladips.tasks:PlanarReaching") is ladips.tasks.PlanarReaching
    for bad, match in [
        ("ladips.tasks.PlanarReaching", "not an import path"),
        ("ladips.nothing:X", "cannot import 'ladips.nothing'"),
        ("ladips.tasks:Nothing", "has no 'Nothing'"),
    ]:
        with pytest.raises(RegistryError, match=match):
            import_object(bad)
    entry = TASKS.resolve("tests.experiments.test_registry:Line")
    assert entry.default_budget() == dict(DEFAULT_BUDGET)
    # options: the constructor's keyword arguments with JSON-scalar defaults
    assert entry.default_options() == {"slope": 2, "name": "a", "noise": 0.0}
    with pytest.raises(RegistryError, match="task 'ladips:__version__' must be a class"):
        TASKS.resolve("ladips:__version__")


def test_register_refuses_bad_names_duplicates_and_fields(line):
    with pytest.raises(RegistryError, match="already registered"):
        register_task("line", Line)
    assert register_task("line", Line, override=True).default_budget()["iterations"] == 30
    for name in ("a:b", "", " x", 3):
        with pytest.raises(RegistryError, match="name must be"):
            register_task(name, Line)
    with pytest.raises(RegistryError, match="budget: unknown fields"):
        register_task("line2", Line, budget={"iteratons": 3})
    with pytest.raises(RegistryError, match="cls must be a class or an import path"):
        register_learner("x", 3)
    with pytest.raises(RegistryError, match=r"unknown task 'lne' \(did you mean 'line'\?\)"):
        TASKS.resolve("lne")


def test_a_user_task_without_optional_protocols_runs(line):
    config = ExperimentConfig(task="line", components=2, samples=30, task_options={"name": "b"})
    assert config.iterations == 3 and config.task_options == {"slope": 2, "name": "b", "noise": 0.0}
    result = run_trial(config, 0)
    assert result.arrays["sub_reward"].shape == (3, 2)
    assert result.presentation == {"reward_axis": "linear"}  # no DeclaresRewardAxis: linear
    assert "trajectories" not in result.arrays and "diversity" not in result.arrays
    for options, match in [
        ({"name": "c"}, r"name: unknown value .c. \(valid: a, b\)"),
        ({"slope": 1.5}, "must be an integer"),
    ]:
        with pytest.raises(ValueError, match=match):
            ExperimentConfig(task="line", task_options=options)


def test_a_pickled_config_carries_its_registry_entries(line):
    config = ExperimentConfig(task="line", components=2, samples=30)
    data = pickle.dumps(config)
    TASKS.unregister("line")
    try:
        assert pickle.loads(data) == config  # as in a spawned worker that never registered it
        assert TASKS["line"].load() is Line
    finally:
        register_task("line", Line, override=True)


def test_plots_use_the_declared_reward_axis(line, tmp_path):
    from matplotlib.figure import Figure

    from ladips.experiments import load_run, run_experiment
    from ladips.experiments.plots import plot_curve

    config = ExperimentConfig(task="line", components=2, samples=30, trials=2, workers=1)
    run_experiment(config, tmp_path, progress=False)
    run = load_run(tmp_path)
    assert run.presentation["reward_axis"] == "linear"
    ax = Figure().add_subplot()
    assert plot_curve([run], "best_reward", ax, scale=run.presentation["reward_axis"])
    assert ax.get_yscale() == "linear"


Mode = Literal["near", "far"]


class Modes(Line):
    """A task whose string options are annotated with ``Literal`` (directly and by an alias)."""

    def __init__(
        self, mode: Mode = "near", shape: Literal["round", "flat"] = "flat", level: int = 2
    ) -> None:
        super().__init__()


def test_option_defaults_and_choices_come_from_the_constructor_signature(capsys):
    entry = register_task("modes", Modes, options=("mode", "level"), help={"mode": "how far"})
    try:
        assert entry.default_options() == {"mode": "near", "level": 2}
        assert entry.option_choices() == {"mode": ("near", "far")}
        assert register_task("modes", Modes, override=True).option_choices() == {
            "mode": ("near", "far"),
            "shape": ("round", "flat"),
        }
        with pytest.raises(ConfigError, match=r"mode: unknown value 'fra' \(did you mean 'far'"):
            ExperimentConfig(task="modes", task_options={"mode": "fra"})
        config = ExperimentConfig(task="modes", task_options={"shape": "round"})
        assert dict(config.task_options) == {"mode": "near", "shape": "round", "level": 2}
        main(["run", "--help"])
        assert "modes: near | far, default near" in " ".join(capsys.readouterr().out.split())
        register_task("modes", Modes, options=("mode", "depth"), override=True)
        with pytest.raises(ConfigError, match=r"options \['depth'\] are not keyword arguments"):
            ExperimentConfig(task="modes")
    finally:
        TASKS.unregister("modes")
