import math
import pickle

import pytest

import ladips
from ladips.experiments import ConfigError, ExperimentConfig, parse_alpha
from ladips.experiments.factory import check_available
from ladips.learners.params import param_specs
from ladips.tasks import PlanarReaching


def test_defaults_are_the_papers_reaching_setting():
    config = ExperimentConfig()
    assert (config.task, config.algorithm) == ("reaching", "ladips")
    assert (config.components, config.iterations, config.samples, config.trials) == (
        10,
        100,
        500,
        20,
    )
    # the hyper-parameters are every field of LaDiPS.Params, at its defaults (one source of truth)
    defaults = {name: spec.default for name, spec in param_specs(ladips.LaDiPS).items()}
    assert dict(config.params) == defaults
    assert (defaults["xi"], defaults["epsilon"], defaults["h"], defaults["alpha"]) == (
        1.0,
        0.5,
        2.0,
        0.0,
    )
    assert config.task_options["tracking"] == "dynamics"
    assert config.max_samples == 0


def test_flat_algorithms_and_the_table_tennis_registration():
    assert ExperimentConfig(algorithm="more").components == 1
    hireps = ExperimentConfig(algorithm="hireps").params
    assert (hireps["epsilon"], hireps["kappa"]) == (0.5, 0.98)
    assert set(hireps) == set(param_specs(ladips.HiREPS))
    with pytest.raises(ConfigError, match="components must be 1"):
        ExperimentConfig(algorithm="creps", components=10)
    if not isinstance(getattr(ladips.tasks, "TableTennis", None), type):
        with pytest.raises(ConfigError, match="unknown task 'table-tennis'"):
            ExperimentConfig(task="table-tennis")  # only tasks that exist are registered
        return
    tt = ExperimentConfig(task="table-tennis")
    assert (tt.components, tt.iterations, tt.samples, tt.max_samples, tt.trials) == (
        8,
        100,
        50,
        1000,
        10,
    )
    assert tt.params["alpha"] == pytest.approx(math.log(3.0))
    assert (tt.params["xi"], tt.params["epsilon"], tt.params["h"]) == (0.5, 0.01, 3.0)


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("ln9.9", math.log(9.9)),
        ("ln 9.9", math.log(9.9)),
        ("ln(9.9)", math.log(9.9)),
        ("log( 3 )", math.log(3)),
        ("LN1", 0.0),
        ("0.5", 0.5),
        (1, 1.0),
        (0.25, 0.25),
    ],
)
def test_parse_alpha(text, value):
    assert parse_alpha(text) == pytest.approx(value)


@pytest.mark.parametrize(
    "text", ["ln", "ln(-1)", "ln0", "exp(1)", "__import__('os')", "ln(2))", True]
)
def test_parse_alpha_refuses(text):
    with pytest.raises(ConfigError, match="alpha"):
        parse_alpha(text)


def test_typos_get_a_suggestion():
    with pytest.raises(ConfigError, match=r"'alhpa'.*did you mean 'alpha'"):
        ExperimentConfig(params={"alhpa": 1.0})
    with pytest.raises(ConfigError, match=r"did you mean 'tracking'"):
        ExperimentConfig(task_options={"trackng": "ideal"})
    with pytest.raises(ConfigError, match=r"did you mean 'reaching'"):
        ExperimentConfig(task="reachin")
    with pytest.raises(ConfigError, match=r"did you mean 'iterations'"):
        ExperimentConfig.from_dict({"iteratons": 3})
    with pytest.raises(ConfigError, match=r"hireps has no hyper-parameter 'xi'"):
        ExperimentConfig(algorithm="hireps", params={"xi": 1.0})


def test_alpha_above_ln_k_is_refused_before_any_work():
    """α ≤ ln K needs K: the learner's constructor checks it, and check_available (which every run
    calls first) refuses the configuration with the learner's message."""
    ok = ExperimentConfig(task="quadratic", components=10, params={"alpha": "ln10"})
    assert ok.params["alpha"] == pytest.approx(math.log(10))
    check_available(ok)
    for config in (
        ExperimentConfig(task="quadratic", components=10, params={"alpha": "ln11"}),
        ExperimentConfig(task="quadratic", components=2, params={"alpha": "ln9.9"}),
    ):
        with pytest.raises(ConfigError, match=r"alpha must be in \[0, ln K\]"):
            check_available(config)


def test_a_task_option_out_of_range_is_refused_by_the_task():
    with pytest.raises(ConfigError, match="task_options: dim_theta must be ≥ 2"):
        check_available(ExperimentConfig(task="four-optima", task_options={"dim_theta": 1}))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"components": "10"}, "components must be an integer"),
        ({"components": True}, "components must be an integer"),
        ({"iterations": 2.5}, "iterations must be an integer"),
        ({"samples": 1}, "samples must be ≥ 2"),
        ({"trials": 0}, "trials must be ≥ 1"),
        ({"seed": -1}, "seed must be ≥ 0"),
        ({"params": {"xi": 0.0}}, r"xi must be in \(0"),
        ({"params": {"epsilon": "big"}}, "epsilon: cannot parse 'big'"),
        ({"params": {"h": float("nan")}}, r"h must be in \(0, inf\), got nan"),
        ({"algorithm": "hireps", "params": {"kappa": 1.5}}, r"kappa must be in \(0, 1"),
        ({"task": "quadratic", "task_options": {"dim_theta": 2.5}}, "dim_theta must be an integer"),
        ({"task": 3}, "task must be a string"),
        ({"algorithm": "nowhere.at.all:Learner"}, "cannot import 'nowhere.at.all'"),
        ({"algorithm": "ladips.policy:GaussianMixturePolicy"}, "has no Params dataclass"),
        ({"max_samples": 100}, "max_samples must be 0"),
        ({"max_samples": "some"}, "max_samples must be an integer ≥ 0 or 'auto'"),
        ({"max_samples": -1}, "max_samples must be an integer ≥ 0 or 'auto'"),
        ({"nonfinite": "ignore"}, "nonfinite: unknown value 'ignore'"),
        ({"params": [1]}, "params must be a mapping"),
        ({"label": 3}, "label must be a string"),
    ],
)
def test_bad_values_are_refused_with_the_field_named(changes, message):
    with pytest.raises(ConfigError, match=message):
        ExperimentConfig(**changes)


def test_integral_floats_are_accepted_as_integers():
    assert ExperimentConfig(iterations=3.0).iterations == 3


def test_json_round_trip_pickle_and_replace():
    config = ExperimentConfig(algorithm="ladips", params={"alpha": "ln9.9"}, trials=3, label="x")
    again = ExperimentConfig.from_json(config.to_json())
    assert again == config
    assert pickle.loads(pickle.dumps(config)) == config
    assert config.replace(trials=5).trials == 5
    with pytest.raises(ConfigError, match="did you mean 'trials'"):
        config.replace(trails=5)
    with pytest.raises(ConfigError, match="not valid JSON"):
        ExperimentConfig.from_json("{")
    with pytest.raises(ConfigError, match="format"):
        ExperimentConfig.from_dict({"format": "other/9"})


def test_trial_hash_is_stable_and_ignores_what_does_not_change_a_trial():
    a = ExperimentConfig(params={"alpha": "ln9.9"})
    assert a.trial_hash() == ExperimentConfig(params={"alpha": math.log(9.9)}).trial_hash()
    assert a.trial_hash() == a.replace(trials=40, workers=2, label="other").trial_hash()
    assert a.trial_hash() != a.replace(seed=1).trial_hash()
    assert a.trial_hash() != a.replace(params={"alpha": 0.0}).trial_hash()
    assert len(a.trial_hash()) == 16 and a.trial_hash() == a.trial_hash()


def test_display_label():
    assert ExperimentConfig(params={"alpha": "ln9.9"}).display_label == "LaDiPS α=ln 9.9"
    assert ExperimentConfig(algorithm="hireps").display_label == "HiREPS"
    assert ExperimentConfig(label="mine").display_label == "mine"


def test_nonfinite_policy_is_validated():
    assert ExperimentConfig(nonfinite="drop").nonfinite == "drop"
    with pytest.raises(ConfigError, match="did you mean 'drop'"):
        ExperimentConfig(nonfinite="dorp")


def test_config_changes_name_the_fields_that_differ():
    from ladips.experiments.config import config_changes

    base = ExperimentConfig(task="quadratic", samples=50)
    assert config_changes(base, base.replace(samples=60)) == "samples: 50 -> 60"
    changed = base.replace(params={"alpha": "ln2"}, task_options={"dim_theta": 3})
    assert config_changes(base.to_dict(), changed) == (
        "params.alpha: 0 -> 0.693147, task_options.dim_theta: 5 -> 3"
    )
    # trials, workers and label change no trial: not differences
    same = base.replace(trials=9, workers=3, label="x")
    assert config_changes(base, same) == f"hash {base.trial_hash()}, now {same.trial_hash()}"


def _literal_tracking() -> bool:
    from typing import Literal, get_origin

    from ladips.experiments.registry import _keywords

    return get_origin(_keywords(PlanarReaching)["tracking"].annotation) is Literal


@pytest.mark.skipif(not _literal_tracking(), reason="PlanarReaching(tracking=...) has no Literal")
def test_a_literal_task_option_takes_its_values_only():
    with pytest.raises(ConfigError, match=r"tracking: unknown value 'perfect'.*ideal"):
        ExperimentConfig(task_options={"tracking": "perfect"})


@pytest.mark.parametrize("value", ["auto", 0, "0", 1000, "1000", 1000.0])
def test_max_samples_is_an_integer_or_auto_from_python_and_json(value):
    config = ExperimentConfig(task="quadratic", samples=100, max_samples=value)
    expected = "auto" if value == "auto" else int(value)
    assert config.max_samples == expected and config.budget.max_samples == expected
    assert ExperimentConfig.from_json(config.to_json()) == config


def test_the_budget_is_resolved_to_plain_integers():
    budget = ExperimentConfig(task="quadratic").budget
    assert (budget.components, budget.iterations, budget.samples, budget.trials) == (4, 30, 100, 5)
    assert all(type(v) is int for v in vars(budget).values())


def test_a_learner_that_chooses_contexts_takes_its_length_from_its_schedule():
    config = ExperimentConfig(task="obstacle", algorithm="svsl")
    # the task's registered schedule: 28 phases of 250 iterations and 100 weight steps; K = 1 at the
    # start (SVSLParams' own, the authors': 61 phases of 350)
    assert (config.iterations, config.components, config.max_samples) == (28 * 250 + 100, 1, 0)
    authors = ExperimentConfig(task="quadratic", algorithm="svsl")
    assert authors.params["n_additions"] == 60 and authors.params["beta"] == 1.0
    assert config.display_label == "SVSL"  # its α is not the gating's entropy bound
    short = config.replace(params={"n_additions": 2, "iterations_per_component": 5})
    assert short.iterations == 3 * 5 + 100
    assert short.replace(iterations=115) == short
    with pytest.raises(ConfigError, match="iterations: the trials of svsl last its schedule"):
        short.replace(iterations=20)
    with pytest.raises(ConfigError, match="max_samples must be 0 for svsl"):
        short.replace(max_samples=1000)
    # a task's reuse budget is for the other learners (table tennis keeps 1000 samples)
    assert ExperimentConfig(task="table-tennis", algorithm="svsl").max_samples == 0
    assert ExperimentConfig(task="obstacle", algorithm="ladips").components == 10


def test_eval_every_is_checked_and_hashed_only_when_not_one():
    config = ExperimentConfig(task="quadratic")
    assert config.eval_every == 1
    for bad in (0, -2, 1.5, "x"):
        with pytest.raises(ConfigError, match="eval_every"):
            config.replace(eval_every=bad)
    # results written before eval_every existed keep their hash
    old = config.to_dict()
    del old["eval_every"]
    assert ExperimentConfig.from_dict(old).trial_hash() == config.trial_hash()
    changed = config.replace(eval_every=5)
    assert changed.trial_hash() != config.trial_hash()
    from ladips.experiments.config import config_changes

    assert config_changes(old, changed) == "eval_every: 1 -> 5"


def test_eval_every_defaults_to_the_learners_registration():
    svsl = ExperimentConfig(task="obstacle", algorithm="svsl")
    assert svsl.eval_every == 250 and svsl.replace(eval_every=5).eval_every == 5
    ladips_ = ExperimentConfig(task="obstacle", algorithm="ladips")
    assert ladips_.eval_every == 1 and ladips_.iterations == 1550
    # another algorithm: its own default period and, for SVSL, its schedule's length
    again = ladips_.replace(algorithm="svsl", params={}, components=1)
    assert (again.eval_every, again.iterations) == (250, svsl.iterations)
