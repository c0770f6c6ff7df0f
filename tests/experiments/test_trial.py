import pickle

import numpy as np
import pytest

from ladips.experiments import run_trial, trial_seeds
from ladips.experiments.factory import build_task
from ladips.experiments.trial import PURPOSES, MetricsLog, finish, start_trial, step


def _assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_trial_seeds_do_not_depend_on_order_or_number_of_trials():
    root = np.random.SeedSequence(7)
    children = root.spawn(5)
    for index in (4, 0, 2):
        seeds = trial_seeds(7, index)
        assert list(seeds) == list(PURPOSES)
        expected = children[index].spawn(len(PURPOSES))
        for seq, want in zip(seeds.values(), expected, strict=True):
            assert seq.generate_state(4).tolist() == want.generate_state(4).tolist()
    states = {seq.generate_state(2).tobytes() for seq in trial_seeds(7, 1).values()}
    assert len(states) == len(PURPOSES)


def test_run_trial_is_a_pure_function(toy_config):
    a, b = run_trial(toy_config, 1), run_trial(toy_config, 1)
    _assert_same(a.arrays, b.arrays)
    other = run_trial(toy_config, 0)
    assert not np.array_equal(a.arrays["policy_A"], other.arrays["policy_A"])


def test_per_iteration_metrics_and_best_sub_policy_curve(reaching_config):
    result = run_trial(reaching_config, 0)
    arrays, T, K = result.arrays, reaching_config.iterations, reaching_config.components
    for key, shape in [
        ("mean_reward", (T,)),
        ("sub_reward", (T, K)),
        ("diversity", (T,)),
        ("point_distance", (T, K, 6)),
        ("gating_entropy", (T,)),
        ("active", (T,)),
        ("gating_mean", (T, K)),
        ("n_failed", (T,)),
        ("n_starved", (T,)),
        ("tell_sub_kl", (T, K)),
        ("tell_sub_eta", (T, K)),
        ("tell_sub_omega", (T, K)),
        ("tell_gating_kl", (T,)),
        ("tell_gating_eta", (T,)),
        ("trajectories", (K, 101, 2)),
        ("scene_points", (6, 2)),
        ("scene_arm", (4, 2)),
        ("policy_A", (K, 15, 2)),
    ]:
        assert arrays[key].shape == shape, key
    best = int(np.argmax(arrays["sub_reward"][-1]))
    assert arrays["best_component"] == best
    np.testing.assert_array_equal(arrays["best_reward"], arrays["sub_reward"][:, best])
    assert np.all((arrays["diversity"] >= 0) & (arrays["diversity"] <= 1.5))
    np.testing.assert_allclose(arrays["scene_arm"][-1], [0.0, 3.0], atol=1e-12)
    assert result.wall_time.shape == (T,) and np.all(result.wall_time > 0)


def test_evaluation_rollouts_do_not_touch_the_learning_samples(toy_config):
    """The learning is the same whatever the evaluation size: its generator is separate."""
    a = run_trial(toy_config, 0)
    b = run_trial(toy_config.replace(eval_samples=9), 0)
    for key in ("policy_A", "policy_cov", "policy_rho", "mean_reward"):
        np.testing.assert_array_equal(a.arrays[key], b.arrays[key])
    assert not np.array_equal(a.arrays["sub_reward"], b.arrays["sub_reward"])


def test_state_restored_from_a_pickle_continues_identically(toy_config):
    config = toy_config.replace(iterations=4)
    task = build_task(config)
    state = start_trial(config, 0, task)
    step(state, task)
    step(state, task)
    copy = pickle.loads(pickle.dumps(state))
    for s in (state, copy):
        while not s.done:
            step(s, task)
    _assert_same(finish(state, task).arrays, finish(copy, task).arrays)


def test_finish_refuses_an_unfinished_state(toy_config):
    task = build_task(toy_config)
    state = start_trial(toy_config, 0, task)
    with pytest.raises(ValueError, match="has done 0 of 3 iterations"):
        finish(state, task)


def test_metrics_log_fills_missing_values_and_drops_inconsistent_ones():
    log = MetricsLog()
    log.append({"a": 1.0, "b": np.ones(2), "name": "x", "c": np.ones(2)})
    log.append({"b": np.zeros(2), "c": np.ones(3)})
    arrays = log.arrays()
    assert sorted(arrays) == ["a", "b"]
    np.testing.assert_array_equal(arrays["a"], [1.0, np.nan])
    np.testing.assert_array_equal(arrays["b"], [[1, 1], [0, 0]])


@pytest.fixture
def nan_task(monkeypatch):
    """The contextual quadratic with a NaN reward for sample 3 of every learning batch."""
    from ladips.tasks import ContextualQuadratic

    real = ContextualQuadratic.evaluate

    def evaluate(self, contexts, thetas, components=None):
        rewards = real(self, contexts, thetas, components)
        if contexts.shape[0] == 40:
            rewards[3] = np.nan
        return rewards

    monkeypatch.setattr(ContextualQuadratic, "evaluate", evaluate)


def test_nonfinite_rewards_raise_by_default_or_are_dropped(toy_config, nan_task):
    with pytest.raises(ValueError, match=r"rewards contains NaN or inf at index \(3,\)"):
        run_trial(toy_config, 0)
    result = run_trial(toy_config.replace(nonfinite="drop"), 0)
    np.testing.assert_array_equal(result.arrays["tell_dropped"], [1, 1, 1])
    assert np.all(np.isfinite(result.arrays["policy_A"]))


def test_updated_sub_policies_are_counted(toy_config):
    """n_updated: sub-policies an update changed (neither starved nor failed)."""
    from ladips.experiments.trial import _updated

    trained = run_trial(toy_config, 0).arrays
    K = toy_config.components
    np.testing.assert_array_equal(trained["n_updated"], K - trained["n_starved"])
    assert trained["n_updated"].max() > 0
    starved = run_trial(toy_config.replace(samples=6), 0).arrays
    assert np.all(starved["n_updated"] == 0) and np.all(starved["n_starved"] == K)
    both = {"sub_starved": np.array([True, False, False]), "sub_failed": np.array([0, 1, 0], bool)}
    assert _updated(both, 3) == 1
    assert _updated({"starved": np.array([True, False]), "failed": False}, 2) == 1
    assert _updated({"starved": np.array([False, False]), "failed": True}, 2) == 0
