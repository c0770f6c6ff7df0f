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


def test_run_trial_does_not_depend_on_the_callers_blas_threads(reaching_config):
    """Threaded BLAS sums in another order: without the trial's own one-thread limit the reaching
    rewards differed after the first update (measured on 2 cores)."""
    from threadpoolctl import threadpool_limits

    config = reaching_config.replace(iterations=4, components=4, samples=200)
    runs = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads):
            runs.append(run_trial(config, 0).arrays)
    _assert_same(*runs)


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
        ("n_updated", (T,)),
        ("tell_updated", (T, K)),
        ("tell_starved", (T, K)),
        ("tell_failed", (T, K)),
        ("tell_kl", (T, K)),
        ("tell_ess", (T, K)),
        ("tell_eta", (T, K)),
        ("tell_omega", (T, K)),
        ("tell_gating_kl", (T,)),
        ("tell_gating_eta", (T,)),
        ("trajectories", (K, 101, 2)),
        ("scene_targets", (6, 2)),
        ("scene_outline", (4, 2)),
        ("scene_target_radius", ()),
        ("summary_diversity", ()),
        ("summary_covered", ()),
        ("policy_A", (K, 15, 2)),
        ("policy_groups", (K,)),
    ]:
        assert arrays[key].shape == shape, key
    assert "mean_trajectory" not in arrays  # (K, T, 2) per iteration: not recorded
    assert result.presentation["reward_axis"] == "log-negative"
    assert result.presentation["scene_unit"] == "m"
    assert result.presentation["summary"] == [
        {"name": "diversity", "label": "diversity distance", "format": ".3f"},
        {"name": "covered", "label": "points covered ≤ 0.1 m (of 6)", "format": ".2f"},
    ]
    assert arrays["summary_diversity"] == arrays["diversity"][-1]
    best = int(np.argmax(arrays["sub_reward"][-1]))
    assert arrays["best_component"] == best
    np.testing.assert_array_equal(arrays["best_reward"], arrays["sub_reward"][:, best])
    assert np.all((arrays["diversity"] >= 0) & (arrays["diversity"] <= 1.5))
    np.testing.assert_allclose(arrays["scene_outline"][-1], [0.0, 3.0], atol=1e-12)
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
    log.append({"b": np.zeros(2), "c": np.ones((2, 3))})  # another trailing shape: dropped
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


def test_updated_sub_policies_are_counted_from_the_core_metrics(toy_config):
    """n_updated / n_starved / n_failed: sums of the core metrics updated / starved / failed."""
    trained = run_trial(toy_config, 0).arrays
    K = toy_config.components
    np.testing.assert_array_equal(trained["n_updated"], trained["tell_updated"].sum(axis=1))
    np.testing.assert_array_equal(trained["n_starved"], trained["tell_starved"].sum(axis=1))
    np.testing.assert_array_equal(
        trained["n_failed"], trained["tell_failed"].sum(axis=1) + trained["tell_gating_failed"]
    )
    np.testing.assert_array_equal(trained["n_updated"], K - trained["n_starved"])
    assert trained["n_updated"].max() > 0
    few = run_trial(toy_config.replace(samples=6), 0).arrays  # 6 samples for K = 3, dθ = 5
    assert np.all(few["n_starved"] > 0)
    assert np.all(few["n_updated"] + few["n_starved"] + few["n_failed"] <= K)


def test_a_learner_without_the_core_metrics_is_refused(toy_config, monkeypatch):
    import ladips

    real = ladips.LaDiPS.update

    def update(self, batch):
        policy, metrics = real(self, batch)
        metrics.pop("starved")
        return policy, metrics

    monkeypatch.setattr(ladips.LaDiPS, "update", update)
    with pytest.raises(ValueError, match=r"metrics lack the core keys \['starved'\]"):
        run_trial(toy_config, 0)


def test_the_activity_threshold_is_the_policys():
    from ladips.experiments import trial
    from ladips.policy import ACTIVE_THRESHOLD

    assert trial.ACTIVE_THRESHOLD is ACTIVE_THRESHOLD


# ---------------------------------------------------------------- learners that choose contexts


def test_a_svsl_trial_runs_its_schedule_and_records_rollouts_and_test_performance(svsl_config):
    result = run_trial(svsl_config, 0)
    a = result.arrays
    assert svsl_config.iterations == 18 and a["mean_reward"].shape == (18,)
    # the batch varies: rollouts are the cumulative sum of each iteration's
    np.testing.assert_array_equal(a["rollouts"], np.cumsum(a["tell_n_rollouts"]))
    assert a["tell_n_rollouts"][-1] == 0  # weight steps after the first draw nothing
    # per-component arrays over the K of each iteration, padded with NaN to the largest K
    K = a["tell_K"]
    K_max = int(K.max())
    assert K_max > 1 and a["tell_updated"].shape == (18, K_max) == a["sub_reward"].shape
    for row, k in zip(a["tell_entropy"], K, strict=True):
        assert np.isfinite(row[:k]).all() or k < K_max  # removal shrinks the last row's K
    assert np.isnan(a["tell_entropy"][0, 1:]).all() and np.isfinite(a["tell_entropy"][0, 0])
    # evaluated after iterations 4, 8, 12, 16 and the last; NaN rows between
    evaluated = np.isfinite(a["test_success"])
    assert np.flatnonzero(evaluated).tolist() == [3, 7, 11, 15, 17]
    assert np.all(np.isfinite(a["test_reward"]) == evaluated)
    assert np.all(np.isfinite(a["gating_entropy"]) == evaluated)
    # the final policy, its K and the summary the obstacle task reports
    final_K = a["policy_A"].shape[0]
    assert a["policy_context_mean"].shape == (final_K, 2) and a["final_active"].shape == (final_K,)
    assert a["summary_components"] == final_K == K[-1]
    assert a["summary_success"] == 100 * a["test_success"][-1]
    assert [s["name"] for s in result.presentation["summary"]] == [
        "success",
        "test_reward",
        "components",
    ]


def test_a_svsl_trial_is_a_pure_function_and_restores_from_a_pickle(svsl_config):
    first = run_trial(svsl_config, 1).arrays
    task = build_task(svsl_config)
    state = start_trial(svsl_config, 1, task)
    for _ in range(9):
        step(state, task)
    state = pickle.loads(pickle.dumps(state))
    while not state.done:
        step(state, task)
    again = finish(state, task).arrays
    assert sorted(first) == sorted(again)
    for key in first:
        np.testing.assert_array_equal(first[key], again[key], err_msg=key)


def test_eval_every_one_is_todays_trial_and_more_leaves_nan_rows(toy_config):
    before = run_trial(toy_config, 0).arrays
    same = toy_config.replace(eval_every=1)
    assert same.trial_hash() == toy_config.trial_hash()
    after = run_trial(same, 0).arrays
    assert sorted(before) == sorted(after)
    for key in before:
        np.testing.assert_array_equal(before[key], after[key], err_msg=key)
    sparse_config = toy_config.replace(eval_every=2)
    assert sparse_config.trial_hash() != toy_config.trial_hash()
    sparse = run_trial(sparse_config, 0).arrays
    # evaluated after iteration 2 and after the last (3); learning untouched by the evaluation
    assert np.isnan(sparse["sub_reward"][0]).all() and np.isfinite(sparse["sub_reward"][1:]).all()
    np.testing.assert_array_equal(sparse["mean_reward"], before["mean_reward"])
    np.testing.assert_array_equal(sparse["policy_A"], before["policy_A"])


def test_metrics_log_pads_per_component_arrays_whose_k_changes():
    log = MetricsLog()
    log.append({"kl": np.ones(1), "trained": np.array([True]), "m": np.ones((1, 2))})
    log.append({"kl": np.full(3, 2.0), "trained": np.array([True, False, True])})
    log.append({"kl": np.full(2, 3.0), "m": np.zeros((2, 3))})  # another trailing shape: dropped
    arrays = log.arrays()
    assert sorted(arrays) == ["kl", "trained"]
    nan = np.nan
    np.testing.assert_array_equal(arrays["kl"], [[1, nan, nan], [2, 2, 2], [3, 3, nan]])
    np.testing.assert_array_equal(arrays["trained"], [[1, nan, nan], [1, 0, 1], [nan] * 3])


class ObstacleWithoutBounds:
    """The obstacle reacher with SVSL's start but without ``context_bounds``."""

    def __init__(self) -> None:
        from ladips.tasks import PlanarObstacle

        self._task = PlanarObstacle()
        self.dim_context, self.dim_theta = 2, self._task.dim_theta
        self.component_start = self._task.component_start

    def sample_contexts(self, n, rng):
        return self._task.sample_contexts(n, rng)

    def evaluate(self, contexts, thetas, components=None):
        return self._task.evaluate(contexts, thetas)

    def initial_policy(self, K, rng):
        return self._task.initial_policy(K, rng)

    def initial_local_experts(self, K, rng):
        return self._task.initial_local_experts(K, rng)


def test_a_learner_that_chooses_contexts_needs_a_task_that_accepts_them(svsl_config):
    import ladips
    from ladips.experiments import ConfigError
    from ladips.experiments.factory import check_available
    from ladips.learners import SVSL
    from ladips.tasks import ContextualQuadratic

    no_bounds = svsl_config.replace(task=f"{__name__}:ObstacleWithoutBounds")
    with pytest.raises(ConfigError, match="does not declare the contexts it accepts"):
        check_available(no_bounds)
    # a task without SVSL's start: the error names the task and the method
    with pytest.raises(ConfigError, match=r"'quadratic'.*initial_local_experts"):
        check_available(svsl_config.replace(task="quadratic", task_options={}))
    # optimize checks the same
    rng = np.random.default_rng(0)
    learner = SVSL(ObstacleWithoutBounds().initial_local_experts(1, rng), n_additions=0)
    with pytest.raises(ValueError, match="context_bounds"):
        ladips.optimize(learner, ContextualQuadratic(dim_context=2), None, None, rng)
    with pytest.raises(ValueError, match="n_samples must be None"):
        ladips.optimize(learner, ladips.tasks.PlanarObstacle(), 3, 100, rng)
